"""Fixtures of the dashboard tests: a data root with small datasets written through storage."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.storage.dataset import ClipAttrs, Dataset


def make_dataset(path, clips: dict[str, dict], frames: int = 4, size=(32, 24)):
    """A dataset whose clips carry source and composite frames and the given step markers.

    `clips` maps clip id -> {"action": ..., "steps": {step: (status, reason)}}.
    """
    ds = Dataset.create(path, attrs={"robot": "ur10_2f85", "pipeline": {"robot": "ur10_2f85", "render": {"feather_px": 0}}})
    W, H = size
    for cid, spec in clips.items():
        attrs = ClipAttrs(source="synthetic", action=spec.get("action", "open"), hand="right", fps=10.0,
                          K=[[30.0, 0, W / 2], [0, 30.0, H / 2], [0, 0, 1]], size=(W, H), num_frames=frames)
        clip = ds.create_clip(cid, attrs)
        t = np.arange(frames, dtype=np.uint8)[:, None, None, None]
        clip.write_array("source/rgb", np.broadcast_to(t * 40, (frames, H, W, 3)).copy())
        comp = np.zeros((frames, H, W, 3), np.uint8)
        comp[..., 0] = 200  # red: tells composite from source in a decoded thumbnail
        clip.write_array("composite/rgb", comp)
        for step, (status, reason) in spec.get("steps", {}).items():
            clip.mark_step(step, key="k", status=status, reason=reason, seconds=0.5)
    return ds


@pytest.fixture()
def dataset_factory():
    """`make_dataset` as a fixture, for tests that build their own datasets."""
    return make_dataset


@pytest.fixture()
def data_root(tmp_path):
    """A data root with two datasets: `kitchen` (one clip done, one failed) and `empty` (no clips)."""
    from embodiswap.tasks.dag import STEP_NAMES

    root = tmp_path / "root"
    root.mkdir()
    done = {s: ("done", "") for s in STEP_NAMES}
    failed = {**{s: ("done", "") for s in STEP_NAMES[:6]}, "ik": ("failed", "IK did not converge on frame 3")}
    make_dataset(root / "kitchen.zarr", {"c000": {"action": "open", "steps": done},
                                          "c001": {"action": "pour", "steps": failed}})
    Dataset.create(root / "empty.zarr")
    return root
