"""`embodiswap robots check`: does a URDF load, solve IK and render? One call, one report.

IK is tested on reachable poses by construction: random joint configurations inside the limits,
their forward kinematics as targets, then solved from random restarts (the solver never sees
the configuration that made the target).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from embodiswap.robots.camera import PinholeCamera, look_at
from embodiswap.robots.ik import solve_poses
from embodiswap.robots.placement import workspace
from embodiswap.robots.render import RobotRenderer, egl_status
from embodiswap.robots.robot import Robot


@dataclass(frozen=True)
class CheckReport:
    """What `check_robot` measured (JSON-ready through `as_dict`)."""

    robot: str
    urdf: str
    dof: int
    joints: list[str]
    tool_link: str
    gripper_joints: list[str]
    aperture_range_m: tuple[float, float]
    ik_poses: int
    ik_success_rate: float
    ik_median_position_error_mm: float
    ik_median_orientation_error_deg: float
    ik_ms_per_pose: float
    renderer: str
    render_note: str
    render_size: tuple[int, int]
    render_ms: float
    robot_pixels: int
    warnings: list[str]
    reach_m: tuple[float, float]
    T_tool_hand: list[list[float]]
    hand_calibration: dict

    def as_dict(self) -> dict:
        """Plain dict for JSON output."""
        return dict(self.__dict__)


def _preview_camera(robot: Robot, q: np.ndarray, size: tuple[int, int]) -> tuple[PinholeCamera, np.ndarray]:
    """A camera that frames the whole arm at configuration q (from link origins)."""
    import torch

    with torch.no_grad():
        frames = robot.chain.forward_kinematics(torch.from_numpy(q[None]), end_only=False)
    pts = np.array([m.get_matrix().numpy()[0, :3, 3] for m in frames.values()])
    centre = (pts.min(0) + pts.max(0)) / 2
    radius = max(0.3, float(np.linalg.norm(pts - centre, axis=1).max()) + 0.15)
    cam = PinholeCamera.from_fov(size[0], size[1], 60.0)
    dist = radius / np.tan(np.deg2rad(18.0))
    eye = centre + dist * np.array([0.75, 0.55, 0.37]) / np.linalg.norm([0.75, 0.55, 0.37])
    return cam, look_at(eye, centre)


def preview_pose(robot: Robot, seed: int = 0) -> np.ndarray:
    """(J,) a readable pose: of 64 random configurations near the middle of the limits, the one
    that holds its links highest on average (arm raised, as in a catalogue picture)."""
    import torch

    q = robot.sample_joints(64, np.random.default_rng(seed), shrink=0.6)
    with torch.no_grad():
        frames = robot.chain.forward_kinematics(torch.from_numpy(q), end_only=False)
    z = np.mean([m.get_matrix().numpy()[:, 2, 3] for m in frames.values()], axis=0)
    return q[int(np.argmax(z))]


def robot_warnings(robot: Robot) -> list[str]:
    """What this robot cannot do that a run would otherwise show only as failed frames."""
    out = []
    if robot.dof < 6:
        ik = robot.spec.ik
        out.append(f"{robot.dof} arm joints between {robot.base_link!r} and {robot.tool_link!r}: with fewer than 6 the tool "
                   "cannot take every position and orientation. IK reaches the hand's position and turns as near its "
                   f"orientation as it can (orientation weight {ik.orientation_weight:g}); a frame is valid within "
                   f"{ik.max_orientation_error_deg:g} degrees of it (ik settings in a robot.json change both; the random "
                   "poses above are the arm's own, always reachable)")
    if not robot.gripper_joints:
        out.append("no gripper joints below the tool link: nothing opens or closes in the composites "
                   "(pass --tool-link if the arm ends higher up)")
    return out


HAND_AXIS_M = 0.08
"""Length of the hand frame's axes drawn on the preview, metres."""


def draw_hand_frame(image: np.ndarray, cam: PinholeCamera, T_world_camera: np.ndarray, T_world_hand: np.ndarray) -> None:
    """Draw the paper's hand frame where `T_tool_hand` puts it (in place, RGB): its forward axis x
    red, y green, its palm normal z blue, from the palm centre, so a calibration can be checked by
    eye (the forward axis should run along the fingers, the palm normal across the closing jaws)."""
    import cv2

    T_camera_hand = np.linalg.inv(T_world_camera) @ T_world_hand
    origin = T_camera_hand[:3, 3]
    if origin[2] <= 1e-3:
        return
    o = np.round(cam.project(origin)).astype(int)
    for axis, colour in ((1, (0, 160, 0)), (2, (0, 0, 255)), (0, (255, 0, 0))):
        end = origin + HAND_AXIS_M * T_camera_hand[:3, axis]
        if end[2] > 1e-3:
            cv2.arrowedLine(image, tuple(int(v) for v in o), tuple(int(v) for v in np.round(cam.project(end))), colour, 2,
                            tipLength=0.2)
    cv2.putText(image, "hand frame: x forward (red), palm normal z (blue)", (8, image.shape[0] - 10),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (40, 40, 40), 1, cv2.LINE_AA)


def check_robot(robot: Robot, poses: int = 200, seed: int = 0, size: tuple[int, int] = (640, 480),
                renderer: str = "auto") -> tuple[CheckReport, np.ndarray]:
    """Solve IK on `poses` random reachable tool poses and render one preview.

    Returns:
        The report and the preview image (H, W, 3) uint8 (robot on a grey background).
    """
    rng = np.random.default_rng(seed)
    q_true = robot.sample_joints(poses, rng)
    targets = robot.fk(q_true)
    t0 = time.perf_counter()
    q, err = solve_poses(robot, targets, robot.spec.ik.model_copy(update={"seed": seed + 1}))
    ik_s = time.perf_counter() - t0
    bound = np.array([robot.spec.ik.max_position_error_m, robot.spec.ik.max_orientation_error_rad])
    ok = np.all(err <= bound, axis=1)

    q_show = preview_pose(robot)
    cam, T_world_camera = _preview_camera(robot, q_show, size)
    status = egl_status() if renderer == "auto" else None
    with RobotRenderer(robot, cam, renderer=renderer) as rr:
        rr.render(q_show, robot.gripper.aperture_range_m[1], np.eye(4), T_world_camera)  # warm-up
        times = []
        for _ in range(3):  # median of three: the machine may be shared
            t0 = time.perf_counter()
            rgb, depth, mask = rr.render(q_show, robot.gripper.aperture_range_m[1], np.eye(4), T_world_camera)
            times.append(time.perf_counter() - t0)
        render_ms = float(np.median(times)) * 1000
        name = rr.renderer_name
    if status is None:
        note = "TinyRenderer (CPU), as asked" if renderer == "tiny" else "EGL, as asked"
    elif status.available and status.software and name == "tiny":
        note = status.note + "; TinyRenderer kept (as fast or faster on a CPU at 640x480); --renderer egl forces EGL"
    else:
        note = status.note
    preview = np.where(mask[..., None], rgb, np.uint8(200)).astype(np.uint8)
    draw_hand_frame(preview, cam, T_world_camera, robot.fk(q_show[None])[0] @ robot.T_tool_hand)
    ws = workspace(robot)
    report = CheckReport(
        warnings=robot_warnings(robot), reach_m=(round(ws.r_min, 3), round(ws.r_max, 3)),
        T_tool_hand=np.round(robot.T_tool_hand, 4).tolist(), hand_calibration=dict(robot.hand_calibration),
        robot=robot.name, urdf=str(robot.urdf.source), dof=robot.dof, joints=robot.joint_names, tool_link=robot.tool_link,
        gripper_joints=list(robot.gripper_joints), aperture_range_m=tuple(round(v, 5) for v in robot.gripper.aperture_range_m),
        ik_poses=poses, ik_success_rate=float(ok.mean()),
        ik_median_position_error_mm=float(np.median(err[:, 0]) * 1000),
        ik_median_orientation_error_deg=float(np.rad2deg(np.median(err[:, 1]))),
        ik_ms_per_pose=ik_s / poses * 1000, renderer=name, render_note=note, render_size=size,
        render_ms=render_ms, robot_pixels=int(mask.sum()),
    )
    return report, preview
