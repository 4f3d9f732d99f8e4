"""inpaint: the frames with the actor removed, the background the robot is drawn over."""

from __future__ import annotations

import numpy as np

from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task

STEP = "inpaint"
VERSION = "1"
UPSTREAM = ("ingest", "segment")
OUTPUTS = "inpaint"


def settings_of(settings) -> dict:
    return settings.inpaint.model_dump()


def compute(ctx: StepContext) -> None:
    backend = load_backend("inpaint", ctx.settings.inpaint.name, **ctx.settings.inpaint.options)
    rgb = np.asarray(backend(ctx.frames, ctx.read("segment/mask")), dtype=np.uint8)
    if rgb.shape != ctx.frames.rgb.shape:
        raise ValueError(f"inpaint backend {ctx.settings.inpaint.name!r} returned shape {rgb.shape}, expected {ctx.frames.rgb.shape}")
    ctx.write("inpaint/rgb", rgb)


task = make_task(STEP, compute, OUTPUTS)
