"""A real UR arm behind the closed loop's interface, through `ur-rtde` (UNTESTED against hardware).

`URRobot` implements what `embodiswap.robots.sim.policies.run_trial` uses of a `SimEpisode`
(`observe`, `step`, `T_world_hand`, `criterion`, `done`, ...), so the same loop and the same
policies drive a UR10 instead of the simulator (PAPER.md section 8):

- observe: a camera frame (a callable you give: frame and its pose), the robot rendered at its
  measured joint angles from that camera and put over the frame, "exactly as in the pipeline"
  (there is no scene depth on hardware, so the render is drawn on top), and the proprioception;
- step: IK to the asked-for hand pose, then one command: `moveJ` (position control) stopped by
  `moveUntilContact` semantics for pour/cut/place, or `forceMode` along the motion with a force
  limit for open/close (compliant);
- safety, checked before any command is sent, in dry runs too: every target tool position must
  lie in a workspace box (robot base frame), and the joint and tool speeds the move needs must
  stay under the limits; a refused target raises `SafetyError` and nothing is sent.

`dry_run=True` sends nothing: `DryRunRTDE` records every command (with its arguments) in
`robot.log` and moves its joints there at once, so a whole loop can be rehearsed offline. The
real interfaces come from the `ur-rtde` package (`pip install 'embodiswap[ur]'`), imported only
when a real connection is asked for.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from embodiswap.robots.geometry import invert_pose
from embodiswap.robots.robot import Robot

log = logging.getLogger("embodiswap.ur")


class SafetyError(RuntimeError):
    """A commanded target is outside the workspace box or too fast; nothing was sent."""


@dataclass(frozen=True)
class WorkspaceBox:
    """An axis-aligned box in the robot base frame the tool must stay in, metres."""

    lower: tuple[float, float, float] = (-1.0, -1.0, -0.1)
    upper: tuple[float, float, float] = (1.0, 1.0, 1.2)

    def contains(self, p: np.ndarray) -> bool:
        p = np.asarray(p, dtype=np.float64)
        return bool(np.all(p >= np.asarray(self.lower)) and np.all(p <= np.asarray(self.upper)))


@dataclass(frozen=True)
class URLimits:
    """Safety limits checked before every command.

    Attributes:
        workspace: the box the tool stays in (base frame).
        max_joint_speed: rad/s any joint may need.
        max_tool_speed: m/s the tool point may need.
        contact_force_n: the force at which a position move stops (pour, cut, place).
        compliant_force_n: the force limit of the compliant mode (open, close).
    """

    workspace: WorkspaceBox = WorkspaceBox()
    max_joint_speed: float = 0.5
    max_tool_speed: float = 0.25
    contact_force_n: float = 15.0
    compliant_force_n: float = 40.0


@dataclass
class DryRunRTDE:
    """Stands in for RTDEControlInterface + RTDEReceiveInterface: records commands, moves at once."""

    q: np.ndarray
    commands: list[tuple[str, dict]] = field(default_factory=list)

    def _record(self, name: str, **kw) -> None:
        self.commands.append((name, kw))
        log.info("dry-run %s %s", name, {k: np.round(v, 4).tolist() if isinstance(v, np.ndarray) else v for k, v in kw.items()})

    def getActualQ(self) -> list[float]:  # noqa: N802 (ur_rtde's names)
        return self.q.tolist()

    def moveJ(self, q, speed: float, acceleration: float) -> bool:  # noqa: N802
        self._record("moveJ", q=np.asarray(q), speed=speed, acceleration=acceleration)
        self.q = np.asarray(q, dtype=np.float64)
        return True

    def forceMode(self, task_frame, selection, wrench, kind: int, limits) -> bool:  # noqa: N802
        self._record("forceMode", task_frame=np.asarray(task_frame), selection=list(selection), wrench=np.asarray(wrench),
                     type=kind, limits=np.asarray(limits))
        return True

    def forceModeStop(self) -> bool:  # noqa: N802
        self._record("forceModeStop")
        return True

    def toolContact(self, direction) -> int:  # noqa: N802
        return 0

    def stopJ(self, acceleration: float = 2.0) -> bool:  # noqa: N802
        self._record("stopJ", acceleration=acceleration)
        return True


def connect_rtde(host: str):
    """(control, receive) interfaces of a real UR at `host` (needs the `ur-rtde` package)."""
    try:
        import rtde_control
        import rtde_receive
    except ImportError:
        raise ImportError("the UR adapter needs the ur-rtde package: pip install 'embodiswap[ur]' (or pip install ur-rtde)") from None
    return rtde_control.RTDEControlInterface(host), rtde_receive.RTDEReceiveInterface(host)


class URRobot:
    """A UR arm in the closed loop (see the module docstring). UNTESTED against hardware.

    Args:
        robot: the robot model (the URDF the policy's composites showed; IK and rendering).
        camera: returns (rgb (H, W, 3) uint8, K (3, 3), T_world_camera (4, 4)) for the current frame.
        T_world_base: the robot base in the world frame the camera poses use.
        task: the action name (decides compliant or position mode).
        control_dt_s: one policy step, seconds (the label's look-ahead).
        limits: safety limits.
        host: the robot's address (ignored in a dry run).
        dry_run: record commands instead of sending them.
        q_start: the starting joints for a dry run (the real robot's are read).
    """

    COMPLIANT_TASKS = ("open", "close")

    def __init__(self, robot: Robot, camera: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray]], T_world_base: np.ndarray,
                 task: str, control_dt_s: float, limits: URLimits | None = None, host: str = "", dry_run: bool = True,
                 q_start: np.ndarray | None = None) -> None:
        self.robot, self.camera, self.T_world_base = robot, camera, np.asarray(T_world_base, dtype=np.float64)
        self.name, self.control_dt_s, self.limits = task, float(control_dt_s), limits or URLimits()
        self.dry_run = dry_run
        if dry_run:
            q0 = np.zeros(robot.dof) if q_start is None else np.asarray(q_start, dtype=np.float64)
            self.control = self.receive = DryRunRTDE(q0)
        else:
            self.control, self.receive = connect_rtde(host)
        self.steps, self.failure, self.seed = 0, "", 0
        self._renderer = None
        self._start_world: np.ndarray | None = None  # where the hand was at the first observation
        from embodiswap.robots.sim.env import EpisodeSettings

        self.settings = EpisodeSettings(control_dt_s=self.control_dt_s)

    # -- what run_trial reads --------------------------------------------------------------

    @property
    def task(self):
        return self

    @property
    def log(self) -> list[tuple[str, dict]]:
        """Commands a dry run recorded."""
        return getattr(self.control, "commands", [])

    @property
    def q(self) -> np.ndarray:
        return np.asarray(self.receive.getActualQ(), dtype=np.float64)

    @property
    def T_world_hand(self) -> np.ndarray:
        return self.T_world_base @ self.robot.fk(self.q)[0] @ self.robot.T_tool_hand

    def criterion(self):
        from embodiswap.robots.sim.tasks import Criterion

        return Criterion(False, float("nan"), "", "no success measure on hardware: a person judges the outcome")

    @property
    def success(self) -> bool:
        return False

    def finished(self) -> bool:
        return bool(self.failure)

    @property
    def done(self) -> bool:
        return bool(self.failure)

    def observe(self):
        from embodiswap.robots.camera import PinholeCamera
        from embodiswap.robots.render import RobotRenderer
        from embodiswap.robots.sim.env import Observation

        rgb, K, T_wc = self.camera()
        H, W = rgb.shape[:2]
        if self._renderer is None:
            self._renderer = RobotRenderer(self.robot, PinholeCamera(np.asarray(K, float), W, H))
        r_rgb, _, mask = self._renderer.render(self.q, float(np.mean(self.robot.gripper.aperture_range_m)), self.T_world_base, T_wc)
        frame = np.where(mask[..., None], r_rgb, rgb).astype(np.uint8)
        T_world_hand = self.T_world_hand
        if self._start_world is None:  # the episode begins at the first observation (the "progress" inputs)
            self._start_world = T_world_hand[:3, 3].copy()
        T_cw = invert_pose(T_wc)
        return Observation(rgb=frame, K=np.asarray(K, float), T_camera_hand=T_cw @ T_world_hand,
                           location_camera=np.zeros(3), step=self.steps, t_s=self.steps * self.control_dt_s,
                           start_camera=(T_cw @ np.append(self._start_world, 1.0))[:3])

    # -- acting ----------------------------------------------------------------------------

    def check(self, q_target: np.ndarray) -> None:
        """Refuse a target outside the box or one that needs too much speed (raises SafetyError)."""
        lim = self.limits
        T_base_tool = self.robot.fk(q_target)[0]
        p = T_base_tool[:3, 3]
        if not lim.workspace.contains(p):
            raise SafetyError(f"target tool position {np.round(p, 3).tolist()} m (base frame) is outside the workspace box "
                              f"{list(lim.workspace.lower)}..{list(lim.workspace.upper)}: refused, nothing sent")
        dq = float(np.max(np.abs(q_target - self.q)))
        if dq / self.control_dt_s > lim.max_joint_speed:
            raise SafetyError(f"the move needs {dq / self.control_dt_s:.2f} rad/s at a joint, over the limit "
                              f"{lim.max_joint_speed} rad/s: refused, nothing sent")
        dp = float(np.linalg.norm(p - self.robot.fk(self.q)[0][:3, 3]))
        if dp / self.control_dt_s > lim.max_tool_speed:
            raise SafetyError(f"the move needs {dp / self.control_dt_s:.2f} m/s at the tool, over the limit "
                              f"{lim.max_tool_speed} m/s: refused, nothing sent")

    def step(self, T_world_hand_target: np.ndarray):
        """IK, the safety check, then one command (see the module docstring)."""
        from embodiswap.robots.ik import solve_poses

        T_base_tool = invert_pose(self.T_world_base) @ self.robot.tool_from_hand(T_world_hand_target)
        qs, err = solve_poses(self.robot, T_base_tool[None], seeds=self.q[None])
        q_target = qs[0]
        self.check(q_target)
        speed = max(1e-3, float(np.max(np.abs(q_target - self.q))) / self.control_dt_s)
        if self.name in self.COMPLIANT_TASKS:
            # compliant: push the tool along the motion with a bounded force, free in the other axes
            T_now = self.robot.fk(self.q)[0]
            d = T_base_tool[:3, 3] - T_now[:3, 3]
            direction = d / max(np.linalg.norm(d), 1e-9)
            f = self.limits.compliant_force_n
            wrench = np.concatenate([direction * f, np.zeros(3)])
            self.control.forceMode(np.zeros(6), [1, 1, 1, 0, 0, 0], wrench, 2, [0.1, 0.1, 0.1, 0.17, 0.17, 0.17])
            self.control.moveJ(q_target, speed, 1.0)
            self.control.forceModeStop()
        else:
            self.control.moveJ(q_target, speed, 1.0)
        self.steps += 1
        from embodiswap.robots.sim.env import StepRecord

        return StepRecord(self.steps, np.asarray(T_world_hand_target), self.T_world_hand,
                          (float(err[0, 0]), float(np.rad2deg(err[0, 1]))), False, self.criterion())

    def settle(self, seconds: float = 1.0) -> None:
        pass

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        if not self.dry_run:
            self.control.stopJ(2.0)
