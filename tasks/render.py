"""render: the robot alone as RGB, metric depth and mask, from the video's own camera."""

from __future__ import annotations

import numpy as np

from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.robot_io import robot_for, robot_identity

STEP = "render"
VERSION = "2"
UPSTREAM = ("ik", "camera")
OUTPUTS = "render"


def settings_of(settings) -> dict:
    return {"renderer": settings.render.renderer, "robot": robot_identity(settings.robot)}


def nearest_valid(valid: np.ndarray) -> np.ndarray | None:
    """(T,) index of the nearest frame where ``valid`` holds (the earlier one on a tie), or None if none does."""
    valid = np.asarray(valid, dtype=bool)
    if not valid.any():
        return None
    idx = np.flatnonzero(valid)
    t = np.arange(len(valid))
    pos = np.clip(np.searchsorted(idx, t), 0, len(idx) - 1)
    prev = idx[np.clip(pos - 1, 0, len(idx) - 1)]
    after = idx[pos]
    return np.where(np.abs(t - prev) <= np.abs(after - t), prev, after)


def hold_nearest(x: np.ndarray, default: float) -> np.ndarray:
    """Fill NaN entries of a (T,) series with the nearest finite one (`default` if none is)."""
    nearest = nearest_valid(np.isfinite(x))
    return np.full_like(x, default) if nearest is None else x[nearest]


def hold_valid_joints(joints: np.ndarray, valid: np.ndarray) -> np.ndarray | None:
    """Joints to draw: (T, J) with each frame whose IK failed given the nearest valid frame's joints.

    A failed frame's joints are whatever the solver stopped at (a branch flip, a link swung
    in front of the camera); drawing them put huge links into composites. Such frames carry no
    label (composite/valid is false there) but stay watchable. None when no frame is valid (the
    clip is drawn without a robot).
    """
    nearest = nearest_valid(valid)
    return None if nearest is None else np.asarray(joints)[nearest]


def compute(ctx: StepContext) -> dict:
    from embodiswap.robots.camera import PinholeCamera
    from embodiswap.robots.render import RobotRenderer

    info = ctx.clip.info
    W, H = info.size
    camera = PinholeCamera(np.asarray(info.K), W, H)
    robot = robot_for(ctx.settings.robot)
    joints = hold_valid_joints(ctx.read("ik/joints"), ctx.read("ik/valid"))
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
                depth = np.full((n, H, W), np.inf, np.float32)  # the renderer's "no robot here"
                mask = np.zeros((n, H, W), bool)
                if joints is not None:  # no valid frame at all: no robot
                    for i, t in enumerate(range(sel.start, sel.stop)):
                        rgb[i], depth[i], mask[i] = renderer.render(joints[t], float(aperture[t]), T_world_base, T_world_camera[t])
                w_rgb.append(rgb)
                w_depth.append(depth)
                w_mask.append(mask)
    finally:
        renderer.close()
    return {"render_renderer": renderer.renderer_name}


task = make_task(STEP, compute, OUTPUTS)
