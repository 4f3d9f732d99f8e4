"""Choose where the robot base stands for a clip, so the arm reaches like the human arm did.

An egocentric video has no robot, so the base pose is a choice. The human arm enters the image
from below and behind the camera; we put the base there and then move it, deterministically,
until the whole gripper trajectory is inside the arm's workspace with a margin.

Procedure (all in the world frame of the camera poses, `up` = settings.world_up):

1. Forward f = the mean camera viewing direction projected on the ground plane, unit.
   Start p0 = mean camera position - behind_m * f - below_m * up. Base z axis = up.
2. Workspace model from the robot itself: 4000 random joint configurations give positions of
   the wrist point w (the origin of the last arm link, fixed in the tool frame, so orientation
   needs are counted) around the shoulder s (origin of the first moving link at rest);
   r_min, r_max = the 2nd and 99.5th percentiles of |w - s|. The margin of a target is
   min(r_max - |w - s|, |w - s| - r_min), metres.
3. Candidates: p0 + a grid of offsets (steps of search_radius_m / 2 along f, sideways and up)
   times 8 yaws. A candidate must stay behind the camera plane and below the camera. Its
   margin is the smallest margin over the valid frames. Candidates are ranked by: margin capped at settings.margin_m (reach
   first), then nearness to p0, then yaw nearest facing forward, then the full margin.
4. The winner is verified with batched IK on up to 40 frames; the report says how many solved.

A user-given `settings.T_world_base` skips the search (its margin is still reported).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from embodiswap.robots.robot import Robot
from embodiswap.robots.spec import PlacementSettings


@dataclass(frozen=True)
class Placement:
    """A base pose and how well it reaches the clip.

    Attributes:
        T_world_base: (4, 4) base pose in the world frame.
        margin_m: smallest workspace margin over the valid frames (negative: some target is outside).
        margins_m: (T,) margin per frame (NaN for invalid frames).
        ik_checked: frames verified by IK.
        ik_solved: of those, frames IK solved within the bounds.
        report: how the pose was chosen (start, offset, yaw, candidates, source).
    """

    T_world_base: np.ndarray
    margin_m: float
    margins_m: np.ndarray
    ik_checked: int
    ik_solved: int
    report: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Workspace:
    """Reach model of an arm: wrist point in the tool frame, shoulder in the base frame, radii."""

    wrist_in_tool: np.ndarray
    shoulder_in_base: np.ndarray
    r_min: float
    r_max: float

    def margins(self, T_base_tool: np.ndarray) -> np.ndarray:
        """(...) margin in metres of tool poses (..., 4, 4) given in the base frame."""
        w = T_base_tool[..., :3, :3] @ self.wrist_in_tool + T_base_tool[..., :3, 3]
        r = np.linalg.norm(w - self.shoulder_in_base, axis=-1)
        return np.minimum(self.r_max - r, r - self.r_min)


def _fk_link(robot: Robot, q: np.ndarray, link: str) -> np.ndarray:
    import torch

    chain = robot.chain
    with torch.no_grad():
        out = chain.forward_kinematics(torch.from_numpy(q), end_only=False)
    if link in out:
        return out[link].get_matrix().numpy()
    raise KeyError(link) from None


def workspace(robot: Robot, samples: int = 4000, seed: int = 0) -> Workspace:
    """The reach model of `robot` (cached on the robot)."""
    ws = robot.__dict__.get("_workspace")
    if ws is not None:
        return ws
    rng = np.random.default_rng(seed)
    q = robot.sample_joints(samples, rng)
    T_tool = robot.fk(q)
    last_link = robot.arm_joints[-1].child
    first_link = robot.arm_joints[0].child
    T_last = _fk_link(robot, q[:1], last_link)[0]
    wrist_in_tool = (np.linalg.inv(T_tool[0]) @ np.append(T_last[:3, 3], 1.0))[:3]
    shoulder = _fk_link(robot, np.zeros((1, robot.dof)), first_link)[0][:3, 3]
    w = T_tool[:, :3, :3] @ wrist_in_tool + T_tool[:, :3, 3]
    r = np.linalg.norm(w - shoulder, axis=-1)
    ws = Workspace(wrist_in_tool, shoulder, float(np.percentile(r, 2)), float(np.percentile(r, 99.5)))
    robot.__dict__["_workspace"] = ws
    return ws


def _base_pose(origin: np.ndarray, forward: np.ndarray, up: np.ndarray, yaw: float) -> np.ndarray:
    side = np.cross(up, forward)
    x = np.cos(yaw) * forward + np.sin(yaw) * side
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(up, x), up, origin
    return T


def place_base(
    robot: Robot,
    T_world_tool: np.ndarray,
    valid: np.ndarray | None,
    T_world_camera: np.ndarray,
    settings: PlacementSettings | None = None,
    verify_ik: bool = True,
) -> Placement:
    """Choose the base pose for a clip (see the module docstring for the procedure).

    Args:
        robot: the robot.
        T_world_tool: (T, 4, 4) wanted tool poses in the world frame.
        valid: (T,) frames that have a target (default: those with finite poses).
        T_world_camera: (T, 4, 4) camera poses in the world frame (OpenCV convention).
        settings: placement settings (default: the robot's spec).
        verify_ik: check the winner with batched IK on up to 40 frames.

    Returns:
        Placement with the base pose, margin and report.
    """
    settings = settings or robot.spec.placement
    T_tool = np.asarray(T_world_tool, dtype=np.float64).reshape(-1, 4, 4)
    T_cam = np.asarray(T_world_camera, dtype=np.float64).reshape(-1, 4, 4)
    ok = np.all(np.isfinite(T_tool), axis=(1, 2))
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(-1)
    ws = workspace(robot)
    up = np.asarray(settings.world_up, dtype=np.float64)
    up /= np.linalg.norm(up)
    cam_pos = T_cam[:, :3, 3].mean(axis=0)
    f = T_cam[:, :3, 2].mean(axis=0)
    f = f - np.dot(f, up) * up
    if np.linalg.norm(f) < 1e-6:  # camera looking straight down: use its image "down" direction
        f = T_cam[:, :3, 1].mean(axis=0)
        f = -(f - np.dot(f, up) * up)
    f /= np.linalg.norm(f)
    side = np.cross(up, f)
    targets = T_tool[ok]
    report: dict = {"frames": int(len(T_tool)), "valid_frames": int(ok.sum())}

    def margins_for(T_world_base: np.ndarray) -> np.ndarray:
        return ws.margins(np.linalg.inv(T_world_base) @ targets) if len(targets) else np.zeros(0)

    if settings.T_world_base is not None:
        T_best = np.asarray(settings.T_world_base, dtype=np.float64)
        report.update(source="user")
    else:
        p0 = cam_pos - settings.behind_m * f - settings.below_m * up
        step = settings.search_radius_m / 2
        offs = np.arange(-2, 3) * step
        yaws = np.arange(8) * (np.pi / 4)
        best, best_key = None, None
        n_cand = 0
        for da in offs:
            for ds in offs:
                for du in offs:
                    origin = p0 + da * f + ds * side + du * up
                    # Stay behind the camera and below it, as a human shoulder is.
                    if np.dot(origin - cam_pos, f) > 0.0 or np.dot(origin - cam_pos, up) > -0.1:
                        continue
                    dist = float(np.sqrt(da * da + ds * ds + du * du))
                    for yaw in yaws:
                        n_cand += 1
                        T = _base_pose(origin, f, up, yaw)
                        m = float(margins_for(T).min()) if len(targets) else 0.0
                        # Meeting the wanted margin matters first, then nearness to the start.
                        key = (round(min(m, settings.margin_m), 4), -dist, -min(yaw, 2 * np.pi - yaw), m)
                        if best_key is None or key > best_key:
                            best, best_key = (T, origin, yaw, dist), key
        T_best, origin, yaw, dist = best
        report.update(source="search", start=p0.round(4).tolist(), forward=f.round(4).tolist(),
                      offset_m=round(dist, 4), yaw_deg=round(float(np.rad2deg(yaw)), 1), candidates=n_cand)
    margins = np.full(len(T_tool), np.nan)
    if len(targets):
        margins[ok] = margins_for(T_best)
    margin = float(np.nanmin(margins)) if ok.any() else float("nan")
    checked = solved = 0
    if verify_ik and len(targets):
        from embodiswap.robots.ik import solve_poses

        pick = np.unique(np.linspace(0, len(targets) - 1, min(40, len(targets))).round().astype(int))
        _, err = solve_poses(robot, np.linalg.inv(T_best) @ targets[pick])
        bound = np.array([robot.spec.ik.max_position_error_m, robot.spec.ik.max_orientation_error_rad])
        checked, solved = len(pick), int(np.all(err <= bound, axis=1).sum())
    report.update(margin_m=round(margin, 4), wanted_margin_m=settings.margin_m, ik_checked=checked, ik_solved=solved,
                  workspace={"r_min_m": round(ws.r_min, 4), "r_max_m": round(ws.r_max, 4)})
    return Placement(T_world_base=T_best, margin_m=margin, margins_m=margins, ik_checked=checked, ik_solved=solved, report=report)
