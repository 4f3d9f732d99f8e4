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


ESTIMATED_MASK_GROWTH = 0.0125
"""An estimated actor mask (any segment backend but the source's annotations) is grown by this
share of the frame width before it is filled (8 px at 640), where the backend takes `dilate_px`
and the run did not set it: the hand's soft, motion-blurred edge and its fingertips on a held
object, which an estimated mask misses, scale with the image. Measured on the real clips (inpaint
and what follows rerun, MediaPipe on the valid composites, `quality.hands_left`): 3 px (the
backends' own default, kept for exact masks) / 8 / 12 px left a hand on 10 / 4 / 0 % of the
kitchen clip's frames, 48 / 28 / 28 % of the spray clip's (16 px: 44 %), 0 % of the GIF's at 3
and 8; at this default (8 / 6 / 5 px for their widths) 4, 28 and 0 %. A wider growth erases more
of the held object's rim (the kitchen plate's). On exact masks growth only costs: temporal
inpainting's PSNR inside the true mask (`make bench`) is 23.01 dB at 3 px, 21.65 at 8."""


def backend_options(settings, width: int) -> dict:
    """The inpaint backend's options for a clip `width` pixels wide: the run's, with `dilate_px`
    from ESTIMATED_MASK_GROWTH for an estimated mask where the backend takes it and it is not set."""
    from embodiswap.models.registry import backend_parameters

    options = dict(settings.inpaint.options)
    if settings.segment.name == "annotations" or "dilate_px" in options:
        return options
    if "dilate_px" not in backend_parameters("inpaint", settings.inpaint.name):
        return options
    return {**options, "dilate_px": max(1, round(ESTIMATED_MASK_GROWTH * width))}


def compute(ctx: StepContext) -> None:
    name = ctx.settings.inpaint.name
    backend = load_backend("inpaint", name, **backend_options(ctx.settings, ctx.clip.info.size[0]))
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
