"""retarget: the hand keypoints to the paper's gripper pose and an aperture (PAPER.md section 3)."""

from __future__ import annotations

import numpy as np

from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.robot_io import robot_for, robot_identity

STEP = "retarget"
VERSION = "1"
UPSTREAM = ("hands",)
OUTPUTS = "retarget"


def settings_of(settings) -> dict:
    return {**settings.retarget.model_dump(), "robot": robot_identity(settings.robot)}


def compute(ctx: StepContext) -> None:
    from embodiswap.robots import retarget as rt

    kp3 = ctx.read("hands/keypoints_3d").astype(np.float64)
    valid = ctx.read("hands/valid")
    hand = ctx.clip.attrs.get("hands_dominant") or ctx.clip.info.hand
    robot = robot_for(ctx.settings.robot)
    s = ctx.settings.retarget
    T_camera_gripper, aperture = rt.retarget_trajectory(
        kp3, hand=hand, valid=valid, gripper=robot.gripper, smoothing=s.smoothing, strength=s.smoothing_strength,
    )
    ctx.write("retarget/gripper_pose", T_camera_gripper.astype(np.float64))
    ctx.write("retarget/aperture", aperture.astype(np.float32))
    ctx.write("retarget/valid", valid & np.all(np.isfinite(T_camera_gripper.reshape(len(valid), -1)), axis=1))


task = make_task(STEP, compute, OUTPUTS)
