"""Choose where the robot base stands for a clip, so the arm reaches like the human arm did.

An egocentric video has no robot, so the base pose is a choice. The human arm enters the image
from below and behind the camera; we put the base there and then move it, deterministically,
until the whole gripper trajectory is inside the arm's workspace with a margin.

Procedure (all in the world frame of the camera poses, `up` = settings.world_up):

1. Forward f = the mean camera viewing direction projected on the ground plane, unit; right r
   = the camera's x axis on the ground plane. Start p0 = mean camera position - behind_m * f
   - below_m * up + side_m * r (- side_m * r for a left hand; 0 when the hand is unknown).
   Base z axis = up.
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
5. The start configuration: of the IK solutions for the first valid frame (64 random starts),
   the 4 that look most like a human arm from the camera are tracked through the clip, and the
   one whose trajectory looks best wins (`arm_look_cost`: the arm at least camera_clearance_m
   from the camera, below the tool in the image, its forearm running from the wrist towards the
   acting hand's shoulder as a human forearm does, few invalid frames). Pass it on:
   `solve_trajectory(..., q_init=placement.q_start)`; tracking keeps that branch.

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
        q_start: (J,) human-looking IK solution for the first valid frame, or None.
        trajectory: the IK trajectory tracked from `q_start` with the robot's IK settings while
            choosing it (`solve_trajectory(robot, inv(T_world_base) @ T_world_tool, valid,
            q_init=q_start)` gives the same), so the caller need not solve it again; or None.
    """

    T_world_base: np.ndarray
    margin_m: float
    margins_m: np.ndarray
    ik_checked: int
    ik_solved: int
    report: dict = field(default_factory=dict)
    q_start: np.ndarray | None = None
    trajectory: object | None = None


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
    *,
    hand: str | None = None,
) -> Placement:
    """Choose the base pose for a clip (see the module docstring for the procedure).

    Args:
        robot: the robot.
        T_world_tool: (T, 4, 4) wanted tool poses in the world frame.
        valid: (T,) frames that have a target (default: those with finite poses).
        T_world_camera: (T, 4, 4) camera poses in the world frame (OpenCV convention).
        settings: placement settings (default: the robot's spec).
        verify_ik: check the winner with batched IK on up to 40 frames, and choose `q_start`.
        hand: "right" or "left", the acting hand: the base starts on that side, like its shoulder.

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
    side = np.cross(up, f)  # left of forward
    right = -side
    sign = {"right": 1.0, "left": -1.0}.get(hand or "", 0.0)
    targets = T_tool[ok]
    report: dict = {"frames": int(len(T_tool)), "valid_frames": int(ok.sum())}

    def margins_for(T_world_base: np.ndarray) -> np.ndarray:
        return ws.margins(np.linalg.inv(T_world_base) @ targets) if len(targets) else np.zeros(0)

    if settings.T_world_base is not None:
        T_best = np.asarray(settings.T_world_base, dtype=np.float64)
        report.update(source="user")
    else:
        p0 = cam_pos - settings.behind_m * f - settings.below_m * up + sign * settings.side_m * right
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
    q_start = trajectory = None
    if verify_ik and len(targets):
        from embodiswap.robots.ik import solve_poses

        pick = np.unique(np.linspace(0, len(targets) - 1, min(40, len(targets))).round().astype(int))
        _, err = solve_poses(robot, np.linalg.inv(T_best) @ targets[pick])
        bound = np.array([robot.spec.ik.max_position_error_m, robot.spec.ik.max_orientation_error_rad])
        checked, solved = len(pick), int(np.all(err <= bound, axis=1).sum())
        q_start, start_info, trajectory = start_configuration(robot, T_best, T_tool, ok, T_cam, settings, return_trajectory=True,
                                                              hand=hand)
        report.update(start_configuration=start_info)
    report.update(margin_m=round(margin, 4), wanted_margin_m=settings.margin_m, ik_checked=checked, ik_solved=solved,
                  workspace={"r_min_m": round(ws.r_min, 4), "r_max_m": round(ws.r_max, 4)})
    return Placement(T_world_base=T_best, margin_m=margin, margins_m=margins, ik_checked=checked, ik_solved=solved,
                     report=report, q_start=q_start, trajectory=trajectory)


SHOULDER_IN_CAMERA_M = np.array([0.2, 0.35, -0.1])
"""Where a right shoulder is in an egocentric camera's frame (x right, y down, z forward), metres;
a left shoulder has x negated. The human forearm runs from the wrist towards it."""
FOREARM_WEIGHT = 1.0
"""Weight of the forearm-direction term of `arm_look_cost` (1 - cos of the angle: 0 to 2)."""


def arm_look_cost(robot: Robot, q: np.ndarray, T_world_base: np.ndarray, T_world_camera: np.ndarray,
                  clearance_m: float, hand: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """How unlike a human arm configurations (K, J) look from cameras (K, 4, 4) or one (4, 4).

    The arm is the polyline through its joint origins, sampled 8 times per segment. Cost =
    10 x the sum of clearance shortfalls (points nearer the camera than `clearance_m`) + the mean
    height of the points above the tool in the image (camera y points down), metres; with `hand`
    ("right"/"left"), + FOREARM_WEIGHT x (1 - cos) of the angle between the robot's forearm
    (wrist point -> elbow, the links around the middle joint of the arm) and the human forearm
    (wrist -> that side's shoulder, `SHOULDER_IN_CAMERA_M`), so the robot's forearm enters the
    image where the human one does.

    Returns:
        cost (K,) and the smallest distance of the arm to the camera (K,), metres.
    """
    import torch

    with torch.no_grad():
        frames = robot.chain.forward_kinematics(torch.from_numpy(np.atleast_2d(q)), end_only=False)
    names = [robot.base_link] + [j.child for j in robot.arm_joints] + [robot.tool_link]
    pts = np.stack([frames[n].get_matrix().numpy()[:, :3, 3] for n in names], axis=1)  # (K, L, 3) base frame
    w = np.linspace(0.0, 1.0, 8, endpoint=False)[None, None, :, None]
    dense = (pts[:, :-1, None] * (1 - w) + pts[:, 1:, None] * w).reshape(len(pts), -1, 3)
    dense = np.concatenate([dense, pts[:, -1:]], axis=1)
    T_camera_base = np.linalg.inv(np.asarray(T_world_camera)) @ T_world_base  # (4, 4) or (K, 4, 4)
    R, t = T_camera_base[..., :3, :3], T_camera_base[..., :3, 3]
    p_cam = np.einsum("...ij,...nj->...ni", R, dense) + t[..., None, :]
    dist = np.linalg.norm(p_cam, axis=-1)
    rise = np.maximum(0.0, p_cam[:, -1:, 1] - p_cam[:, :-1, 1]).mean(axis=1)
    cost = 10.0 * np.maximum(0.0, clearance_m - dist).sum(axis=1) + rise
    if hand in ("right", "left"):
        J = len(robot.arm_joints)
        joints_cam = np.einsum("...ij,...nj->...ni", R, pts) + t[..., None, :]  # (K, L, 3)
        elbow, wrist = joints_cam[:, J // 2], joints_cam[:, J // 2 + 1]
        shoulder = SHOULDER_IN_CAMERA_M * np.array([1.0 if hand == "right" else -1.0, 1.0, 1.0])
        d_robot = elbow - wrist
        d_human = shoulder - wrist
        cos = np.sum(d_robot * d_human, axis=-1) / (np.linalg.norm(d_robot, axis=-1) * np.linalg.norm(d_human, axis=-1) + 1e-9)
        cost = cost + FOREARM_WEIGHT * (1.0 - cos)
    return cost, dist.min(axis=1)


def start_configuration(robot: Robot, T_world_base: np.ndarray, T_world_tool: np.ndarray, valid: np.ndarray,
                        T_world_camera: np.ndarray, settings: PlacementSettings, candidates: int = 4,
                        return_trajectory: bool = False, hand: str | None = None):
    """The first-frame IK solution whose tracked trajectory looks most like a human arm.

    The `candidates` best-looking solutions of the first valid frame are each tracked through
    the clip (quickly: no batched re-solves where tracking is lost); the winner has the lowest
    mean look cost over up to 20 frames, with each invalid frame costing 10, and is then
    solved in full (the trajectory returned with `return_trajectory`).

    Returns:
        (q_start or None, report dict), and the winner's IKResult too with `return_trajectory`.
    """
    from embodiswap.robots.ik import ik_solutions, solve_trajectory

    frames = np.flatnonzero(valid)
    sols = ik_solutions(robot, np.linalg.inv(T_world_base) @ T_world_tool[frames[0]])
    if not len(sols):
        return (None, {"solutions": 0}, None) if return_trajectory else (None, {"solutions": 0})
    cost0, _ = arm_look_cost(robot, sols, T_world_base, T_world_camera[frames[0]], settings.camera_clearance_m, hand)
    order = np.argsort(cost0)[:candidates]
    T_base_tool = np.linalg.inv(T_world_base) @ T_world_tool
    look = frames[np.unique(np.linspace(0, len(frames) - 1, min(20, len(frames))).round().astype(int))]
    best = None
    for k in order:
        # a quick trajectory per candidate (no batched re-solves where tracking is lost); the
        # winner is solved in full below
        res = solve_trajectory(robot, T_base_tool, valid, q_init=sols[k], batch_fallback=False)
        cost, clearance = arm_look_cost(robot, res.joints[look], T_world_base, T_world_camera[look], settings.camera_clearance_m, hand)
        total = float(cost.mean() + 10.0 * (1.0 - res.valid[frames].mean()))
        if best is None or total < best[0]:
            best = (total, k, float(clearance.min()), float(res.valid[frames].mean()), res)
    total, k, clearance, ok, res = best
    if return_trajectory:
        res = solve_trajectory(robot, T_base_tool, valid, q_init=sols[k])
    info = {"solutions": int(len(sols)), "tried": int(len(order)), "cost": round(total, 4),
            "camera_clearance_m": round(clearance, 4), "ik_valid_fraction": round(ok, 4)}
    return (sols[k], info, res) if return_trajectory else (sols[k], info)
