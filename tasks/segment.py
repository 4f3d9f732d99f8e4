"""segment: the actor's body mask: both hands and forearms (`segment/mask`, what is removed) and
the dominant arm alone (`segment/dominant_mask`, what the robot replaces).

It depends on `hands` as well as `ingest`: the embedded default grows the mask from the hand
keypoints, and the paper's SAM2 is prompted with points from them.
"""

from __future__ import annotations

import numpy as np

from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.hands import read_track

STEP = "segment"
VERSION = "2"
UPSTREAM = ("ingest", "hands")
OUTPUTS = "segment"


def settings_of(settings) -> dict:
    return settings.segment.model_dump()


def compute(ctx: StepContext) -> dict:
    backend = load_backend("segment", ctx.settings.segment.name, **ctx.settings.segment.options)
    track = read_track(ctx)
    if hasattr(backend, "split_masks"):
        mask, dominant = backend.split_masks(ctx.frames, track)
    else:
        mask = dominant = backend(ctx.frames, track)
    mask, dominant = np.asarray(mask, dtype=bool), np.asarray(dominant, dtype=bool)
    T, H, W = ctx.frames.num_frames, ctx.frames.rgb.shape[1], ctx.frames.rgb.shape[2]
    if mask.shape != (T, H, W) or dominant.shape != (T, H, W):
        raise ValueError(f"segment backend {ctx.settings.segment.name!r} returned a mask of shape {mask.shape}, expected {(T, H, W)}")
    ctx.write("segment/mask", mask)
    ctx.write("segment/dominant_mask", dominant & mask)
    return {"segment_other_hand_frames": int(np.any(mask & ~dominant, axis=(1, 2)).sum())}


task = make_task(STEP, compute, OUTPUTS)
