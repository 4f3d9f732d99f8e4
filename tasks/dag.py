"""The per-clip DAG: every step module, in an order that respects its upstream steps.

```
ingest --+--> hands --+--> segment ---> inpaint ------------------+
         |            +--> depth -----------------------------------+--> blend --> labels --> inspect
         |            |  (segment, depth) --> camera --+             |        |
         |            +--> retarget ------------------+--> ik ---> render ---+
         +--------------------------------------------------------> (quality: errors against ground truth)
```
`camera` (T_world_camera per frame) follows `segment` and `depth`: visual odometry tracks the
background outside the actor mask, with metric scale where there is depth. `ik`, `render` and
`labels` take their camera poses from it.
`retarget` takes `depth` too: where the depth backend measures the frames as seen, the hand is put
at the distance its palm has in the depth map (`depth/hand`).
`segment` and `depth` take the hands because the embedded defaults grow the mask from the
keypoints and anchor depth on the hand (the paper's SAM2 is prompted from them too).
"""

from __future__ import annotations

import importlib
from functools import lru_cache
from types import ModuleType

from embodiswap.tasks.base import step_key
from embodiswap.tasks.settings import PipelineSettings

STEP_NAMES: tuple[str, ...] = (
    "ingest", "hands", "segment", "depth", "camera", "inpaint", "retarget", "ik", "render", "blend", "labels", "quality", "inspect",
)  # fmt: skip


@lru_cache(maxsize=None)
def step_module(step: str) -> ModuleType:
    """The module of a step (`embodiswap.tasks.<step>`), which defines STEP, VERSION, UPSTREAM,
    OUTPUTS, settings_of(settings), compute(ctx) and task."""
    if step not in STEP_NAMES:
        raise KeyError(f"unknown step {step!r}; steps: {', '.join(STEP_NAMES)}")
    return importlib.import_module(f"embodiswap.tasks.{step}")


def upstream(step: str) -> tuple[str, ...]:
    return tuple(step_module(step).UPSTREAM)


def ancestors(step: str) -> tuple[str, ...]:
    """Every step `step` depends on, directly or not, nearest first (breadth first)."""
    out: list[str] = []
    todo = list(upstream(step))
    while todo:
        u = todo.pop(0)
        if u not in out:
            out.append(u)
            todo += upstream(u)
    return tuple(out)


def downstream(step: str) -> set[str]:
    """Every step that depends on `step`, directly or not."""
    out: set[str] = set()
    for s in STEP_NAMES:
        if step in upstream(s) or out.intersection(upstream(s)):
            out.add(s)
    return out


def clip_keys(clip_hash: str, settings: PipelineSettings, boundary: dict | None = None) -> dict[str, str]:
    """The cache key of every step of a clip, all known before anything runs.

    `boundary` (the clip's Therblig span from `boundaries.json`, `ClipBoundary.key_part()`) is
    part of the key of the steps that use it (`USES_BOUNDARY`: labels), so a changed boundary
    reruns labels and what follows, nothing upstream.
    """
    keys: dict[str, str] = {}
    for s in STEP_NAMES:
        mod = step_module(s)
        own = mod.settings_of(settings)
        if boundary is not None and getattr(mod, "USES_BOUNDARY", False):
            own = {"settings": own, "boundary": boundary}
        keys[s] = step_key(s, mod.VERSION, clip_hash, {u: keys[u] for u in mod.UPSTREAM}, own)
    return keys
