"""segment: the actor's body mask (hand and forearm).

It depends on `hands` as well as `ingest`: the embedded default grows the mask from the hand
keypoints, and the paper's SAM2 is prompted with points from them.
"""

from __future__ import annotations

import numpy as np

from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.hands import read_track

STEP = "segment"
VERSION = "1"
UPSTREAM = ("ingest", "hands")
OUTPUTS = "segment"


def settings_of(settings) -> dict:
    return settings.segment.model_dump()


def compute(ctx: StepContext) -> None:
    backend = load_backend("segment", ctx.settings.segment.name, **ctx.settings.segment.options)
    mask = np.asarray(backend(ctx.frames, read_track(ctx)), dtype=bool)
    T, H, W = ctx.frames.num_frames, ctx.frames.rgb.shape[1], ctx.frames.rgb.shape[2]
    if mask.shape != (T, H, W):
        raise ValueError(f"segment backend {ctx.settings.segment.name!r} returned a mask of shape {mask.shape}, expected {(T, H, W)}")
    ctx.write("segment/mask", mask)


task = make_task(STEP, compute, OUTPUTS)
