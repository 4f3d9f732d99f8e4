"""depth: metric scene depth along the optical axis, the robot is composited against it."""

from __future__ import annotations

import numpy as np

from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.hands import read_track

STEP = "depth"
VERSION = "1"
UPSTREAM = ("ingest", "hands")
OUTPUTS = "depth"


def settings_of(settings) -> dict:
    return settings.depth.model_dump()


def compute(ctx: StepContext) -> dict:
    backend = load_backend("depth", ctx.settings.depth.name, **ctx.settings.depth.options)
    est = backend(ctx.frames, read_track(ctx))
    T, H, W = ctx.frames.num_frames, ctx.frames.rgb.shape[1], ctx.frames.rgb.shape[2]
    depth = np.asarray(est.depth_m, dtype=np.float32)
    if depth.shape != (T, H, W):
        raise ValueError(f"depth backend {ctx.settings.depth.name!r} returned shape {depth.shape}, expected {(T, H, W)}")
    ctx.write("depth/metric", depth)
    # Recorded on the clip so every consumer knows whether scene objects can hide the robot.
    return {"depth_scene_occlusion": bool(est.scene_occlusion)}


task = make_task(STEP, compute, OUTPUTS)
