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

    W, H = ctx.clip.info.size
    with ctx.writer("composite/rgb", (H, W, 3), np.uint8) as w:
        for sel in ctx.chunks():  # every frame on its own: chunk by chunk
            bg = ctx.read("inpaint/rgb", frames=sel)
            scene_depth = ctx.read("depth/metric", frames=sel)
            rgb, depth, mask = ctx.read("render/rgb", frames=sel), ctx.read("render/depth", frames=sel), ctx.read("render/mask", frames=sel)
            out = np.empty_like(bg)
            for t in range(bg.shape[0]):
                out[t] = composite(bg[t], scene_depth[t], rgb[t], depth[t], mask[t], feather_px=ctx.settings.render.feather_px)
            w.append(out)
    # A composite frame is valid where the robot stands at the hand's pose (hand found, IK ok).
    ctx.write("composite/valid", ctx.read("ik/valid") & ctx.read("retarget/valid"))


task = make_task(STEP, compute, OUTPUTS)
