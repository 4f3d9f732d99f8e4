"""blend: the robot over the inpainted frame, whichever of robot and scene is nearer per pixel."""

from __future__ import annotations

import numpy as np

from embodiswap.tasks.base import StepContext, make_task

STEP = "blend"
VERSION = "2"  # 2: frames whose robot comes within render.min_camera_distance_m of the camera are not valid
UPSTREAM = ("render", "inpaint", "depth")
OUTPUTS = "composite"


def settings_of(settings) -> dict:
    return {"feather_px": settings.render.feather_px, "min_camera_distance_m": settings.render.min_camera_distance_m}


def nearest_robot_depth(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(n,) the robot's nearest rendered depth per frame, metres (inf where it is not drawn; pure)."""
    d = np.where(np.asarray(mask, bool), np.asarray(depth, np.float64), np.inf)
    return d.reshape(len(d), -1).min(axis=1) if d.size else np.full(len(d), np.inf)


def compute(ctx: StepContext) -> dict:
    from embodiswap.robots.composite import composite

    W, H = ctx.clip.info.size
    nearest = []
    with ctx.writer("composite/rgb", (H, W, 3), np.uint8) as w:
        for sel in ctx.chunks():  # every frame on its own: chunk by chunk
            bg = ctx.read("inpaint/rgb", frames=sel)
            scene_depth = ctx.read("depth/metric", frames=sel)
            rgb, depth, mask = ctx.read("render/rgb", frames=sel), ctx.read("render/depth", frames=sel), ctx.read("render/mask", frames=sel)
            nearest.append(nearest_robot_depth(depth, mask))
            out = np.empty_like(bg)
            for t in range(bg.shape[0]):
                out[t] = composite(bg[t], scene_depth[t], rgb[t], depth[t], mask[t], feather_px=ctx.settings.render.feather_px)
            w.append(out)
    # A composite frame is valid where the robot stands at the hand's pose (hand found, IK ok) and
    # keeps out of the wearer's head (not nearer the camera than min_camera_distance_m)
    nearest = np.concatenate(nearest) if nearest else np.zeros(0)
    posed = ctx.read("ik/valid") & ctx.read("retarget/valid")
    at_camera = posed & (nearest < ctx.settings.render.min_camera_distance_m)
    ctx.write("composite/valid", posed & ~at_camera)
    return {"blend_robot_at_camera_frames": np.flatnonzero(at_camera).tolist()}


task = make_task(STEP, compute, OUTPUTS)
