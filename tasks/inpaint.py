"""inpaint: the frames with the actor removed, the background the robot is drawn over."""

from __future__ import annotations

import numpy as np

from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.chunking import local, plan_for, windows

STEP = "inpaint"
VERSION = "2"
UPSTREAM = ("ingest", "segment")
OUTPUTS = "inpaint"


def settings_of(settings) -> dict:
    return settings.inpaint.model_dump()


def compute(ctx: StepContext) -> None:
    name = ctx.settings.inpaint.name
    backend = load_backend("inpaint", name, **ctx.settings.inpaint.options)
    plan = plan_for("inpaint", name, backend)
    T = ctx.num_frames
    W, H = ctx.clip.info.size
    with ctx.writer("inpaint/rgb", (H, W, 3), np.uint8) as w:
        if plan.mode == "clip":  # a backend that looks at the whole clip: lazy frames and mask
            calls = [(slice(0, T), slice(0, T), ctx.lazy_frames, ctx.clip.frames("segment/mask"))]
        else:  # each chunk, with `reach` frames of context on both sides for a temporal backend
            calls = ((win, keep, None, None) for win, keep in windows(T, ctx.chunk_frames, plan))
        for win, keep, frames, mask in calls:
            if frames is None:
                frames, mask = ctx.frames_of(win), ctx.read("segment/mask", frames=win)
            rgb = backend(frames, mask)
            n = win.stop - win.start
            if np.shape(rgb) != (n, H, W, 3):
                raise ValueError(f"inpaint backend {name!r} returned shape {np.shape(rgb)}, expected {(n, H, W, 3)}")
            for sel in (ctx.chunks() if plan.mode == "clip" else [keep]):
                w.append(np.asarray(rgb[local(sel, win)], dtype=np.uint8))


task = make_task(STEP, compute, OUTPUTS)
