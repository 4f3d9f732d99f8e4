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
    T = joints.shape[0]
    rgb = np.zeros((T, H, W, 3), np.uint8)
    depth = np.zeros((T, H, W), np.float32)
    mask = np.zeros((T, H, W), bool)
    renderer = RobotRenderer(robot, camera, renderer=ctx.settings.render.renderer)
    try:
        for t in range(T):
            rgb[t], depth[t], mask[t] = renderer.render(joints[t], float(aperture[t]), T_world_base, T_world_camera[t])
    finally:
        renderer.close()
    ctx.write("render/rgb", rgb)
    ctx.write("render/depth", depth)
    ctx.write("render/mask", mask)
    return {"render_renderer": renderer.renderer_name}


task = make_task(STEP, compute, OUTPUTS)
