"""ik: place the robot base for the clip, then solve the joints that put the tool on the
retargeted gripper poses. Unreachable frames are kept, marked invalid with the reason.

With `placement.cover_actor` (the default) and a clip with intrinsics and an actor mask, the base
and the arm's start are also chosen by how the robot's silhouette covers the dominant arm
(`segment/dominant_mask`, read chunk by chunk onto placement's coarse grid)."""

from __future__ import annotations

import re

import numpy as np

from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.robot_io import robot_for, robot_identity

STEP = "ik"
VERSION = "7"  # 7: quick trajectories tracked together (ik.track_trajectories); 6: the look cost on every valid frame
UPSTREAM = ("retarget", "camera", "segment")
OUTPUTS = "ik"


def settings_of(settings) -> dict:
    return {**settings.ik.model_dump(), "placement": settings.placement.model_dump(), "robot": robot_identity(settings.robot)}


def image_inputs(ctx: StepContext) -> dict:
    """`place_base`'s image keywords for the clip: K, image size, the actor mask on placement's
    grid (the dominant arm where segment wrote it, else the whole actor), the gripper aperture
    and the hand detector's confidence as frame weights; {} without K or a mask."""
    from embodiswap.robots.placement import grid_masks, grid_size

    clip = ctx.clip
    name = next((n for n in ("segment/dominant_mask", "segment/mask") if clip.has_array(n)), None)
    if name is None or clip.info.K is None:
        return {}
    size = tuple(clip.info.size)
    grid = grid_size(size)
    actor = [grid_masks(ctx.read(name, frames=sel), grid) for sel in ctx.chunks()]
    out = {"K": np.asarray(clip.info.K, dtype=np.float64), "image_size": size,
           "actor_mask": np.concatenate(actor) if actor else np.zeros((0, grid[1], grid[0]), bool),
           "aperture_m": ctx.read("retarget/aperture")}
    if clip.has_array("hands/confidence"):
        out["frame_weight"] = ctx.read("hands/confidence")
    return out


def compute(ctx: StepContext) -> dict:
    from embodiswap.robots.ik import solve_trajectory, torch_threads
    from embodiswap.robots.placement import place_base

    robot = robot_for(ctx.settings.robot)
    s = ctx.settings.ik
    T_camera_gripper = ctx.read("retarget/gripper_pose")
    valid = ctx.read("retarget/valid")
    T_world_camera = ctx.read("camera/pose")
    T_world_tool = robot.tool_from_hand(T_world_camera @ T_camera_gripper)
    ik_settings = robot.spec.ik.model_copy(update={k: v for k, v in {
        "max_position_error_m": s.max_position_error_m, "max_orientation_error_deg": s.max_orientation_error_deg,
    }.items() if v is not None})
    placement_settings = robot.spec.placement
    if s.base is not None:
        placement_settings = placement_settings.model_copy(update={"T_world_base": s.base})
    hand = ctx.clip.acting_hand
    image = image_inputs(ctx) if ctx.settings.placement.cover_actor else {}
    # the base goes to the acting hand's side, and the first frame starts from the arm pose the
    # placement chose (elbow out, away from the camera; with the image, over the human arm), not
    # from a random IK branch
    with torch_threads(1):  # small batched solves: one thread is several times faster
        placement = place_base(robot, T_world_tool, valid, T_world_camera, placement_settings, hand=hand, **image)
        T_base_tool = np.linalg.inv(placement.T_world_base) @ T_world_tool
        if placement.trajectory is not None and ik_settings == robot.spec.ik:
            result = placement.trajectory  # the placement already tracked this trajectory from q_start
        else:
            result = solve_trajectory(robot, T_base_tool, valid, ik_settings, q_init=placement.q_start,
                                      init_solves="K" in image)
    # reason codes by kind (decimal amounts masked: "IK error # mm / # deg over the bound ..."); the
    # per-frame amounts are in ik/error
    kinds = [re.sub(r"\d+\.\d+", "#", r) for r in result.reason]
    reasons = sorted(set(kinds) - {""})
    codes = np.array([0 if r == "" else 1 + reasons.index(r) for r in kinds], dtype=np.uint8)
    ctx.write("ik/joints", result.joints.astype(np.float64))
    ctx.write("ik/error", np.nan_to_num(result.error, nan=np.inf).astype(np.float64))
    ctx.write("ik/valid", np.asarray(result.valid, dtype=bool))
    ctx.write("ik/reason", codes)
    margin = float(placement.margin_m)
    start = placement.report.get("start_configuration", {})
    return {
        "ik_base_pose": np.asarray(placement.T_world_base).tolist(),
        # the placement's own estimate on its grid (the quality step measures the render)
        "ik_placement_image": {k: start[k] for k in ("image_coverage", "image_area_ratio") if k in start} or None,
        # None when no frame has a target (no hand found): NaN is not JSON, the clip is marked instead
        "ik_reach_margin_m": margin if np.isfinite(margin) else None,
        "ik_no_target": not bool(np.any(valid)),
        "ik_reasons": ["ok", *reasons],
        "ik_valid_fraction": result.success_rate,
    }


task = make_task(STEP, compute, OUTPUTS)
