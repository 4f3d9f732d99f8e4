"""render: the robot alone as RGB, metric depth and mask, from the video's own camera."""

from __future__ import annotations

import numpy as np

from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.robot_io import robot_for, robot_identity

STEP = "render"
VERSION = "1"
UPSTREAM = ("ik", "camera")
OUTPUTS = "render"


def settings_of(settings) -> dict:
    return {"renderer": settings.render.renderer, "robot": robot_identity(settings.robot)}


def hold_nearest(x: np.ndarray, default: float) -> np.ndarray:
    """Fill NaN entries of a (T,) series with the nearest finite one (`default` if none is)."""
    ok = np.isfinite(x)
    if not ok.any():
        return np.full_like(x, default)
    idx = np.flatnonzero(ok)
    nearest = idx[np.abs(np.arange(len(x))[:, None] - idx[None]).argmin(axis=1)]
    return x[nearest]


def compute(ctx: StepContext) -> dict:
    from embodiswap.robots.camera import PinholeCamera
    from embodiswap.robots.render import RobotRenderer

    info = ctx.clip.info
    W, H = info.size
    camera = PinholeCamera(np.asarray(info.K), W, H)
    robot = robot_for(ctx.settings.robot)
    joints = ctx.read("ik/joints")
    aperture = hold_nearest(ctx.read("retarget/aperture"), default=robot.gripper.aperture_range_m[1])
    T_world_camera = ctx.read("camera/pose")
    T_world_base = np.asarray(ctx.clip.attrs["ik_base_pose"], dtype=np.float64)
    renderer = RobotRenderer(robot, camera, renderer=ctx.settings.render.renderer)
    try:  # chunk by chunk: the joints and poses are small, the images are written as they are drawn
        with ctx.writer("render/rgb", (H, W, 3), np.uint8) as w_rgb, ctx.writer("render/depth", (H, W), np.float32) as w_depth, \
                ctx.writer("render/mask", (H, W), bool) as w_mask:
            for sel in ctx.chunks():
                n = sel.stop - sel.start
                rgb = np.zeros((n, H, W, 3), np.uint8)
                depth = np.zeros((n, H, W), np.float32)
                mask = np.zeros((n, H, W), bool)
                for i, t in enumerate(range(sel.start, sel.stop)):
                    rgb[i], depth[i], mask[i] = renderer.render(joints[t], float(aperture[t]), T_world_base, T_world_camera[t])
                w_rgb.append(rgb)
                w_depth.append(depth)
                w_mask.append(mask)
    finally:
        renderer.close()
    return {"render_renderer": renderer.renderer_name}


task = make_task(STEP, compute, OUTPUTS)
