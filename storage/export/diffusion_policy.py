"""diffusion_policy's replay buffer: a Zarr *format 2* store that its `ReplayBuffer` opens.

Layout (all episodes concatenated along time, time first):

```
<out>.zarr/
  data/img          (N, H, W, 3) uint8   the composited frames, one frame a chunk
  data/state        (N, 16) float32      T_camera_gripper, row-major (labels/proprio)
  data/action       (N, 9) float32       relative pose label: translation (m) + 6D rotation
  data/label_valid  (N,) bool
  meta/episode_ends (E,) int64           exclusive cumulative end of each episode
```

Root attributes name the clips, actions and fps of the episodes. Compression is Blosc (zstd,
byte shuffle) from numcodecs, which every zarr 2 reader has.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from embodiswap.storage.dataset import Dataset
from embodiswap.storage.export import common


def export(ds: Dataset, out: Path, clip_ids: list[str], *, valid_only: bool = False,
           progress: common.Progress | None = None) -> dict[str, Any]:
    """Write the clips as one replay buffer at `out` (a new folder)."""
    import zarr
    from numcodecs import Blosc

    W, H = common.frame_sizes(ds, clip_ids)
    lengths = [ds.clip(c).info.num_frames if not valid_only else int(np.asarray(ds.clip(c).read_array("labels/valid")).sum())
               for c in clip_ids]
    N = int(sum(lengths))
    root = zarr.open_group(str(out), mode="w-", zarr_format=2)
    data, meta = root.create_group("data"), root.create_group("meta")
    comp = Blosc(cname="zstd", clevel=3, shuffle=Blosc.SHUFFLE)
    img = data.create_array("img", shape=(N, H, W, 3), chunks=(1, H, W, 3), dtype="uint8", compressors=comp)
    state = data.create_array("state", shape=(N, 16), chunks=(max(N, 1), 16), dtype="float32", compressors=comp)
    action = data.create_array("action", shape=(N, 9), chunks=(max(N, 1), 9), dtype="float32", compressors=comp)
    valid = data.create_array("label_valid", shape=(N,), chunks=(max(N, 1),), dtype="bool", compressors=comp)
    ends, start, episodes = [], 0, []
    all_state, all_action, all_valid = [], [], []
    for cid in clip_ids:
        ep = common.read_episode(ds, cid, valid_only=valid_only)
        stop = start + ep.length
        img[start:stop] = ep.frames
        all_state.append(ep.state)
        all_action.append(ep.action_label)
        all_valid.append(ep.valid)
        ends.append(stop)
        episodes.append({"clip_id": cid, "action": ep.action, "fps": ep.fps, "length": ep.length})
        start = stop
        if progress is not None:
            progress.advance(ep.length)
    if N:
        state[:] = np.concatenate(all_state)
        action[:] = np.concatenate(all_action)
        valid[:] = np.concatenate(all_valid)
    meta.create_array("episode_ends", shape=(len(ends),), chunks=(max(len(ends), 1),), dtype="int64",
                      compressors=comp)[:] = np.asarray(ends, dtype=np.int64)
    root.attrs.update({"embodiswap": {"dataset": str(ds.path), "episodes": episodes, "valid_only": valid_only,
                                      "state": "T_camera_gripper (4x4, row-major), metres",
                                      "action": "relative pose label: translation (m) + 6D rotation"}})
    return {"episodes": len(clip_ids), "frames": N}
