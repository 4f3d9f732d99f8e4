"""retarget: the hand keypoints to the paper's gripper pose and an aperture (PAPER.md section 3).

Where the depth step measured the hand (`depth/hand`), the hand is first put at that distance
(`retarget.hand_depth`) and turned so its palm lies at the depths measured there
(`retarget.palm_tilt`); a frame whose detected hand is far too small or large for it (a
misfit, `retarget.max_depth_ratio`), or whose palm the measured depths would turn too far (a
contradicted palm, `retarget.max_palm_turn_deg`), gets no pose. `retarget/keypoints_3d` keeps the keypoints the
gripper pose was made from."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.lifting import (
    REFERENCE_FPS,
    depth_ratio,
    frames_at,
    palm_tilts,
    scale_to_measured_depth,
    tilt_to_measured_depth,
)
from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.robot_io import robot_for, robot_identity

STEP = "retarget"
VERSION = "4"  # 4: a palm the measured depths contradict gets no pose (retarget.max_palm_turn_deg); 3: its palm tilted to the measured depths (retarget.palm_tilt), retarget/keypoints_3d; 2: the hand at the depth backend's measured distance (retarget.hand_depth), misfits dropped
UPSTREAM = ("hands", "depth")
OUTPUTS = "retarget"


def settings_of(settings) -> dict:
    return {**settings.retarget.model_dump(), "robot": robot_identity(settings.robot)}


def measures_hand_depth(settings) -> bool:
    """Whether retarget puts the hand at the depth map's distance (`retarget.hand_depth`)."""
    mode = settings.retarget.hand_depth
    if mode == "auto":
        from embodiswap.models.registry import backend_class

        return not getattr(backend_class("hands", settings.hands.name), "DISTANCE_KNOWN", False)
    return mode == "measured"


def compute(ctx: StepContext) -> dict:
    from embodiswap.robots import retarget as rt

    kp3 = ctx.read("hands/keypoints_3d").astype(np.float64)
    valid = ctx.read("hands/valid")
    hand = ctx.clip.acting_hand
    s = ctx.settings.retarget
    info: dict = {"retarget_hand_depth": "fitted"}
    scale = np.ones(len(valid))
    if measures_hand_depth(ctx.settings) and ctx.clip.has_array("depth/hand"):
        rate = ctx.clip.info.fps / REFERENCE_FPS
        measured = ctx.read("depth/hand")
        ratio = depth_ratio(kp3, valid, measured, surface_offset_m=s.surface_offset_m)
        misfit = np.zeros(len(valid), bool)
        if s.max_depth_ratio > 1.0:  # a detection whose size says another distance is a misfit: no pose
            misfit = np.isfinite(ratio) & (np.abs(np.log(np.where(np.isfinite(ratio), ratio, 1.0))) > np.log(s.max_depth_ratio))
            valid = valid & ~misfit
        kp3, scale = scale_to_measured_depth(kp3, valid, measured, surface_offset_m=s.surface_offset_m,
                                             sigma_frames=3.0 * rate, median_frames=frames_at(7, rate) | 1)
        K = np.asarray(ctx.clip.info.K, np.float64)
        contradicted = np.zeros(len(valid), bool)
        tilts = None
        if s.palm_tilt or s.max_palm_turn_deg < 180.0:
            tilts = palm_tilts(kp3, valid, measured, K, surface_offset_m=s.surface_offset_m)  # once, for both below
            # a palm the depth map would turn far is the detector's flip: no pose
            contradicted = np.isfinite(tilts[1]) & (tilts[1] > s.max_palm_turn_deg)
            valid = valid & ~contradicted
        tilted = np.zeros(len(valid), bool)
        if s.palm_tilt:
            kp3, tilted = tilt_to_measured_depth(kp3, valid, measured, K, surface_offset_m=s.surface_offset_m, tilts=tilts)
        if np.any(scale != 1.0) or misfit.any() or tilted.any() or contradicted.any():
            moved = scale[valid] if valid.any() else np.ones(1)
            info = {"retarget_hand_depth": "measured", "retarget_depth_scale_median": round(float(np.median(moved)), 4),
                    "retarget_depth_scale_range": [round(float(moved.min()), 4), round(float(moved.max()), 4)],
                    "retarget_depth_misfit_frames": int(misfit.sum()),
                    "retarget_palm_contradicted_frames": int(contradicted.sum()),
                    "retarget_depth_ratio_median": round(float(np.nanmedian(ratio)), 4) if np.isfinite(ratio).any() else None,
                    "retarget_palm_tilted_frames": int(tilted.sum())}
    robot = robot_for(ctx.settings.robot)
    res = rt.retarget_hand(kp3, hand, valid, aperture_range_m=robot.gripper.aperture_range_m,
                           smoothing=ctx.settings.retarget, fps=ctx.clip.info.fps)
    # NaN marks frames with no pose (no hand, degenerate palm); `retarget/valid` says which.
    ctx.write("retarget/gripper_pose", res.T_camera_hand.astype(np.float64))
    ctx.write("retarget/aperture", res.aperture_m.astype(np.float32))
    ctx.write("retarget/valid", np.asarray(res.valid, dtype=bool))
    # how far the hand was moved along its rays, so a viewer draws the keypoints where the gripper is
    ctx.write("retarget/hand_scale", np.asarray(scale, dtype=np.float32))
    ctx.write("retarget/keypoints_3d", np.where(np.asarray(valid)[:, None, None], kp3, np.nan).astype(np.float32))
    return info


task = make_task(STEP, compute, OUTPUTS)
