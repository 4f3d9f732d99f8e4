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
    hand = ctx.clip.acting_hand
    robot = robot_for(ctx.settings.robot)
    res = rt.retarget_hand(kp3, hand, valid, aperture_range_m=robot.gripper.aperture_range_m,
                           smoothing=ctx.settings.retarget, fps=ctx.clip.info.fps)
    # NaN marks frames with no pose (no hand, degenerate palm); `retarget/valid` says which.
    ctx.write("retarget/gripper_pose", res.T_camera_hand.astype(np.float64))
    ctx.write("retarget/aperture", res.aperture_m.astype(np.float32))
    ctx.write("retarget/valid", np.asarray(res.valid, dtype=bool))


task = make_task(STEP, compute, OUTPUTS)
