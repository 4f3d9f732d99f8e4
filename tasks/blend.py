"""blend: the robot over the inpainted frame, whichever of robot and scene is nearer per pixel."""

from __future__ import annotations

import numpy as np

from embodiswap.tasks.base import StepContext, make_task

STEP = "blend"
VERSION = "1"
UPSTREAM = ("render", "inpaint", "depth")
OUTPUTS = "composite"


def settings_of(settings) -> dict:
    return {"feather_px": settings.render.feather_px}


def compute(ctx: StepContext) -> None:
    from embodiswap.robots.composite import composite

    bg = ctx.read("inpaint/rgb")
    scene_depth = ctx.read("depth/metric")
    rgb, depth, mask = ctx.read("render/rgb"), ctx.read("render/depth"), ctx.read("render/mask")
    out = np.empty_like(bg)
    for t in range(bg.shape[0]):
        out[t] = composite(bg[t], scene_depth[t], rgb[t], depth[t], mask[t], feather_px=ctx.settings.render.feather_px)
    ctx.write("composite/rgb", out)
    # A composite frame is valid where the robot stands at the hand's pose (hand found, IK ok).
    ctx.write("composite/valid", ctx.read("ik/valid") & ctx.read("retarget/valid"))


task = make_task(STEP, compute, OUTPUTS)
