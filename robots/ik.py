"""Inverse kinematics for whole trajectories: batched restarts to start, seeded tracking after.

- Every frame after the first solved one is PyBullet IK seeded from the last good frame (fast,
  and it stays on the same branch of the solution set, so joints do not flip), then polished
  by a few damped least-squares steps until it meets the bounds, and by a longer polish from
  the last good frame if that fails.
- A frame where that fails right after a valid frame is polished from a few starts around the
  last good solution (only a solution near it can be valid: a far one is a flip).
- The first frame, and a frame after one without a target or an invalid one, is solved by
  pytorch-kinematics in one batch with `restarts` random starts (plus the last good solution);
  restart rounds stop early for a pose far out of reach (`GIVE_UP_POSITION_M`).
- Joint limits always hold. Every frame gets its position error (m) and orientation error
  (geodesic angle, rad). A frame over a bound, or whose joints jump more than
  `max_joint_step_rad` from the previous valid frame (plus the target's own rotation since that
  frame: a wrist joint follows a hand that turns 20 degrees in a frame, which is no flip), is
  marked invalid with the reason; its
  joints are the best attempt, so a renderer can still show it.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from embodiswap.robots.geometry import quat_from_matrix, rot_log
from embodiswap.robots.robot import Robot
from embodiswap.robots.spec import IKSettings


@dataclass(frozen=True)
class IKResult:
    """Joint trajectory for a tool-pose trajectory.

    Attributes:
        joints: (T, J) float64 arm joint values (rad or m), in `robot.joint_names` order.
        error: (T, 2) float64 [position error m, orientation error rad] against the target.
        valid: (T,) bool, within the bounds and without a jump.
        reason: T strings, "" for valid frames, else why the frame is invalid.
        method: T strings, "batch", "track", "restarts near" or "init" (q_init kept, `init_solves`):
            which solver produced the frame.
    """

    joints: np.ndarray
    error: np.ndarray
    valid: np.ndarray
    reason: list[str]
    method: list[str]

    @property
    def success_rate(self) -> float:
        """Fraction of valid frames."""
        return float(np.mean(self.valid)) if len(self.valid) else 0.0


def pose_error(T: np.ndarray, T_target: np.ndarray) -> np.ndarray:
    """(..., 2) [position error m, geodesic orientation error rad] between poses (..., 4, 4)."""
    dp = np.linalg.norm(T[..., :3, 3] - T_target[..., :3, 3], axis=-1)
    R = np.swapaxes(T[..., :3, :3], -1, -2) @ T_target[..., :3, :3]
    # atan2(sin, cos) rather than arccos(cos): exact to rounding near 0, where the bounds are
    # (arccos turns a 1e-16 change of the cosine into 1e-9 rad at a 1e-7 rad error)
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    sin = 0.5 * np.linalg.norm(np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                                         R[..., 1, 0] - R[..., 0, 1]], axis=-1), axis=-1)
    return np.stack([dp, np.arctan2(sin, cos)], axis=-1)


@contextmanager
def torch_threads(n: int = 1):
    """Run the block with torch on `n` CPU threads (restored after).

    The batched solves are many small matrix operations: on the 2-core machine one thread made
    `solve_poses` 5x faster than two (0.24 s against 1.19 s a pose, under load), since threads
    only add synchronisation there.
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


GIVE_UP_POSITION_M = 0.05
"""A pose whose best batched solution still misses by more than this is taken as out of reach:
no further restart rounds are spent on it (the frame is marked invalid with its error)."""


class NumpyChain:
    """Forward kinematics and the geometric Jacobian of the arm chain in numpy (product of exponentials).

    IK calls these thousands of times on one to a few configurations at a time, where
    pytorch-kinematics' per-call overhead dominates (about 1 ms a call on this 2-core machine
    against tens of microseconds here). Built from the robot's pytorch-kinematics chain at
    q = 0: each joint's screw axis in the base frame and the tool pose M, so that
    T_base_tool(q) = exp([S_0] q_0) ... exp([S_J-1] q_J-1) M; results match the chain's own to
    rounding (tests/robots/test_ik_numpy_chain.py).
    """

    def __init__(self, robot: Robot):
        import torch

        chain = robot.chain
        J = robot.dof
        with torch.no_grad():
            frames = chain.forward_kinematics(torch.zeros(1, J, dtype=torch.float64), end_only=False)
        self.M = frames[robot.tool_link].get_matrix().numpy()[0].astype(np.float64)
        self.w = np.zeros((J, 3))  # unit rotation axis (revolute), base frame at q = 0
        self.p = np.zeros((J, 3))  # a point on it
        self.v = np.zeros((J, 3))  # translation axis (prismatic)
        self.revolute = np.zeros(J, dtype=bool)
        for i, joint in enumerate(robot.arm_joints):
            W = frames[joint.child].get_matrix().numpy()[0]
            axis = chain.find_frame(joint.child).joint.axis.detach().cpu().numpy().astype(np.float64)
            a = W[:3, :3] @ (axis / np.linalg.norm(axis))
            self.revolute[i] = joint.type != "prismatic"
            if self.revolute[i]:
                self.w[i], self.p[i] = a, W[:3, 3]
            else:
                self.v[i] = a
        w = self.w
        zero = np.zeros(J)
        self._K = np.stack([np.stack([zero, -w[:, 2], w[:, 1]], -1), np.stack([w[:, 2], zero, -w[:, 0]], -1),
                            np.stack([-w[:, 1], w[:, 0], zero], -1)], axis=1)  # (J, 3, 3) cross-product matrices
        self._KK = self._K @ self._K
        self._wpv = np.stack([self.w, self.p, self.v], axis=-1)  # (J, 3, 3) columns w, p, v
        # every link of the chain: its pose at q = 0 and how many joints (from the base) move it,
        # read by moving one joint at a time (a serial chain: the joints before a link move it)
        self._links: dict[str, tuple[int, np.ndarray]] = {}
        with torch.no_grad():
            moved = [chain.forward_kinematics(torch.from_numpy(np.eye(J)[i:i + 1] * 0.5), end_only=False)
                     for i in range(J)]
        for name, frame in frames.items():
            M = frame.get_matrix().numpy()[0].astype(np.float64)
            k = max((i + 1 for i in range(J) if not np.allclose(moved[i][name].get_matrix().numpy()[0], M, atol=1e-9)),
                    default=0)
            self._links[name] = (k, M)

    def _exps(self, q: np.ndarray) -> np.ndarray:
        """(N, J, 4, 4) every joint's motion by q (N, J), in the base frame at q = 0, in one
        vectorised Rodrigues step (a prismatic joint has no axis w, so its rotation is the identity
        and its translation q v)."""
        N, J = q.shape
        E = np.zeros((N, J, 4, 4))
        E[..., 3, 3] = 1.0
        s, c = np.sin(q)[..., None, None], np.cos(q)[..., None, None]
        R = np.eye(3) + s * self._K + (1.0 - c) * self._KK  # (N, J, 3, 3)
        E[..., :3, :3] = R
        # a rotation about the axis through p; p and v are zero where they do not apply
        E[..., :3, 3] = self.p - (R @ self.p[..., None])[..., 0] + q[..., None] * self.v
        return E

    def fk(self, q: np.ndarray) -> np.ndarray:
        """T_base_tool (N, 4, 4) for joints q (N, J)."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        E = self._exps(q)
        P = E[:, 0]
        for i in range(1, q.shape[1]):
            P = P @ E[:, i]
        return P @ self.M

    def link_poses(self, q: np.ndarray, links) -> dict[str, np.ndarray]:
        """Poses (N, 4, 4) in the base frame of the chain's `links` (names) for joints q (N, J), as
        pytorch-kinematics' `forward_kinematics(q, end_only=False)` gives them, in numpy."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        N, J = q.shape
        E = self._exps(q)
        prefix = [np.broadcast_to(np.eye(4), (N, 4, 4))]
        for i in range(max((self._links[n][0] for n in links), default=0)):
            prefix.append(prefix[-1] @ E[:, i])
        return {n: prefix[self._links[n][0]] @ self._links[n][1] for n in links}

    @property
    def link_names(self) -> list[str]:
        """The chain's links, base to tool."""
        return list(self._links)

    def fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool poses (N, 4, 4) and geometric Jacobians (N, 6, J): rows 0-2 the tool origin's
        linear velocity, rows 3-5 the angular velocity, both in the base frame."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        N, J = q.shape
        E = self._exps(q)
        before = np.empty((N, J, 4, 4))  # the motion of the joints before joint i
        before[:, 0] = np.eye(4)
        for i in range(1, J):
            before[:, i] = before[:, i - 1] @ E[:, i - 1]
        T = before[:, -1] @ E[:, -1] @ self.M
        # each joint's axis w, point p and translation axis v (columns) carried by the joints before it
        wpv = before[..., :3, :3] @ self._wpv  # (N, J, 3, 3)
        w_now, v_now = wpv[..., 0], wpv[..., 2]  # zero for prismatic, zero for revolute joints
        r = T[:, None, :3, 3] - wpv[..., 1] - before[..., :3, 3]  # from each axis' point to the tool
        lin = np.stack([w_now[..., 1] * r[..., 2] - w_now[..., 2] * r[..., 1],
                        w_now[..., 2] * r[..., 0] - w_now[..., 0] * r[..., 2],
                        w_now[..., 0] * r[..., 1] - w_now[..., 1] * r[..., 0]], axis=1)  # (N, 3, J): w x r
        Jac = np.empty((N, 6, J))
        Jac[:, :3] = lin + np.swapaxes(v_now, 1, 2)
        Jac[:, 3:] = np.swapaxes(w_now, 1, 2)
        return T, Jac


def numpy_chain(robot: Robot) -> NumpyChain:
    """The robot's `NumpyChain`, built once and kept on the robot."""
    c = robot.__dict__.get("_numpy_chain")
    if c is None:
        c = NumpyChain(robot)
        robot.__dict__["_numpy_chain"] = c
    return c


def _wrap_near(q: np.ndarray, ref: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Shift revolute values by whole turns towards `ref`, staying inside the limits."""
    q = q.copy()
    for k in (-1, 1):
        for _ in range(2):
            cand = q + k * 2 * np.pi
            better = (np.abs(cand - ref) < np.abs(q - ref)) & (cand >= limits[:, 0]) & (cand <= limits[:, 1])
            q = np.where(better, cand, q)
    return q


def _disconnect(pb, client: int) -> None:
    if pb.isConnected(client):
        pb.disconnect(client)


class _Solver:
    """Per-robot IK state: the PyBullet client for tracking and the revolute mask.

    The client is disconnected when the solver is closed or garbage-collected with its robot:
    PyBullet keeps a connected client's world (the robot's meshes, about 44 MB for the UR10e)
    until it is disconnected, so a process that loaded a robot per trial grew by that much a trial.
    """

    def __init__(self, robot: Robot):
        import weakref

        from embodiswap.robots._pybullet import load_urdf, pybullet

        pb = pybullet()
        self.pb = pb  # (no reference to the robot: the robot holds the solver, and a cycle would
        # keep the client's world alive until a full garbage collection)
        self.client = pb.connect(pb.DIRECT)
        self._release = weakref.finalize(self, _disconnect, pb, self.client)
        self.body = load_urdf(pb, self.client, str(robot.urdf.path), useFixedBase=True)
        names = {}
        for i in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            names[info[1].decode()] = (i, info[2], info[12].decode())
        self.movable = [i for i, t, _ in sorted(names.values()) if t != pb.JOINT_FIXED]
        self.arm = [names[n][0] for n in robot.joint_names]
        self.arm_slot = [self.movable.index(i) for i in self.arm]
        link_index = {child: i for i, _, child in names.values()}
        self.tool = link_index[robot.tool_link]
        self.revolute = np.array([j.type != "prismatic" for j in robot.arm_joints])
        lim = self.limits = robot.joint_limits
        n = len(self.movable)
        self.lower, self.upper = np.full(n, -2 * np.pi), np.full(n, 2 * np.pi)
        self.lower[self.arm_slot], self.upper[self.arm_slot] = lim[:, 0], lim[:, 1]
        self.ranges = self.upper - self.lower
        # PyBullet's base frame is the URDF root link frame; the arm base may be a child of it.
        self.T_root_base = robot.T_root_base

    def close(self) -> None:
        self._release()
        self.client = None

    def set_q(self, q: np.ndarray) -> None:
        # one call for the arm (six resetJointState calls cost as much as the IK call they seed)
        self.pb.resetJointStatesMultiDof(self.body, self.arm, [[float(v)] for v in q], physicsClientId=self.client)

    def tool_pose(self, q: np.ndarray) -> np.ndarray:
        """T_base_tool (4, 4) from PyBullet's forward kinematics."""
        self.set_q(q)
        st = self.pb.getLinkState(self.body, self.tool, computeForwardKinematics=True, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = np.array(self.pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        T[:3, 3] = st[4]
        return np.linalg.inv(self.T_root_base) @ T

    def track(self, T_target: np.ndarray, q_seed: np.ndarray, iterations: int) -> np.ndarray:
        """PyBullet IK seeded from q_seed; returns arm joints (J,) inside the limits."""
        pb = self.pb
        T_root = self.T_root_base @ T_target
        quat = quat_from_matrix(T_root[:3, :3])
        self.set_q(q_seed)
        rest = np.zeros(len(self.movable))
        rest[self.arm_slot] = q_seed
        sol = pb.calculateInverseKinematics(
            self.body, self.tool, T_root[:3, 3].tolist(), quat.tolist(),
            lowerLimits=self.lower.tolist(), upperLimits=self.upper.tolist(), jointRanges=self.ranges.tolist(),
            restPoses=rest.tolist(), maxNumIterations=iterations, residualThreshold=1e-7, physicsClientId=self.client,
        )
        q = np.asarray(sol, dtype=np.float64)[self.arm_slot]
        lim = self.limits
        q = np.where(self.revolute, _wrap_near(q, q_seed, lim), q)
        return np.clip(q, lim[:, 0], lim[:, 1])


def _solver(robot: Robot) -> _Solver:
    s = robot.__dict__.get("_ik_solver")
    if s is None or s.client is None:
        s = _Solver(robot)
        robot.__dict__["_ik_solver"] = s
    return s


LEASH_SLACK_RAD = 0.5
"""The polish from the last good frame stops once it is this much farther from it than the joint
step a frame may take (one full damped least-squares step, `refine` caps them at 0.5): it is
heading for another branch, which the step bound would refuse."""

STALL_ITERATIONS = 5
STALL_GAIN = 0.05
"""`refine` gives a row up when `STALL_ITERATIONS` steps lowered its error by less than this share."""


def refine(robot: Robot, q: np.ndarray, T_target: np.ndarray, iterations: int, settings: IKSettings,
           leash: float | None = None) -> np.ndarray:
    """Damped least-squares steps (batched) from q (N, J) towards T_target (N, 4, 4), within limits.

    A row stops when it is within 5% of the error bounds, or when `STALL_ITERATIONS` steps
    brought its (bound-scaled) error down by less than `STALL_GAIN` (a target out of reach, or
    a start held at a joint limit: more steps do not bring it in). With `leash` (rad or m), a row
    also stops once a joint has moved more than that from where the row started: for a polish
    whose result is only wanted near its start (on the kitchen clip 120 of 125 polishes from
    the last good frame that met the bounds did so 0.7-3.5 rad away, and were thrown away).
    """
    chain = numpy_chain(robot)
    q = np.array(q, dtype=np.float64, copy=True)
    lim = robot.joint_limits
    tol = np.array([settings.max_position_error_m, settings.max_orientation_error_rad]) * 0.05
    w = float(settings.orientation_weight)
    active = np.ones(len(q), dtype=bool)
    ref_score = np.full(len(q), np.inf)  # each row's error STALL_ITERATIONS steps ago
    q_start = q.copy() if leash is not None else None
    for it in range(iterations):
        if leash is not None and it:
            active &= np.max(np.abs(q - q_start), axis=1) <= leash
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        T, J = chain.fk_jacobian(q[idx])  # (n, 4, 4), (n, 6, J)
        # the error twist; its two norms are the pose error (one rotation log, no pose_error call)
        e = np.concatenate([T_target[idx, :3, 3] - T[:, :3, 3],
                            rot_log(T_target[idx, :3, :3] @ np.swapaxes(T[:, :3, :3], -1, -2))], axis=-1)
        err = np.stack([np.linalg.norm(e[:, :3], axis=-1), np.linalg.norm(e[:, 3:], axis=-1)], axis=-1)
        done = (err[:, 0] < tol[0]) & (err[:, 1] < tol[1])
        if it % STALL_ITERATIONS == 0:
            score = err[:, 0] / tol[0] + err[:, 1] / tol[1]
            done |= score > (1.0 - STALL_GAIN) * ref_score[idx]
            ref_score[idx] = score
        active[idx[done]] = False
        idx, J, e = idx[~done], J[~done], e[~done]
        if not len(idx):
            break
        if w != 1.0:  # an arm of fewer than 6 joints: reach the position, turn as near as it can
            e[:, 3:] *= w
            J = np.concatenate([J[:, :3], w * J[:, 3:]], axis=1)
        lam2 = 1e-4 + 1e-2 * np.sum(e**2, axis=-1)
        qi = q[idx]
        free = np.ones_like(qi, dtype=bool)
        for _pass in range(2):
            # Active set: a joint held at its limit and pushed outward drops out of the step,
            # so the others do the work instead of the whole step being clipped away.
            Jf = J * free[:, None, :]
            JJt = Jf @ np.swapaxes(Jf, -1, -2) + lam2[:, None, None] * np.eye(6)
            dq = np.einsum("nij,nj->ni", np.swapaxes(Jf, -1, -2), np.linalg.solve(JJt, e[..., None])[..., 0])
            blocked = ((qi <= lim[:, 0] + 1e-9) & (dq < 0)) | ((qi >= lim[:, 1] - 1e-9) & (dq > 0))
            if not blocked.any():
                break
            free &= ~blocked
        step = np.max(np.abs(dq), axis=-1, keepdims=True)
        dq *= np.minimum(1.0, 0.5 / np.maximum(step, 1e-12))
        q[idx] = np.clip(q[idx] + dq, lim[:, 0], lim[:, 1])
    return q


def solve_poses(
    robot: Robot,
    T_base_tool: np.ndarray,
    settings: IKSettings | None = None,
    seeds: np.ndarray | None = None,
    rounds: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Solve independent poses in one batch with random restarts (pytorch-kinematics).

    Args:
        robot: the robot.
        T_base_tool: (N, 4, 4) target tool poses in the base frame.
        settings: IK settings (default: the robot's).
        seeds: (N, J) preferred configurations, tried first; among solutions within the bounds
            the one nearest the seed wins (so consecutive frames stay on one branch).
        rounds: restart rounds at most (the first with a quarter of the restarts).

    Returns:
        joints (N, J) float64 and error (N, 2) [m, rad].
    """
    import pytorch_kinematics as pk
    import torch

    settings = settings or robot.spec.ik
    T_target = np.asarray(T_base_tool, dtype=np.float64).reshape(-1, 4, 4)
    N, J = len(T_target), robot.dof
    if N == 0:
        return np.zeros((0, J)), np.zeros((0, 2))
    rng = np.random.default_rng(settings.seed)
    lim = robot.joint_limits
    bound = np.array([settings.max_position_error_m, settings.max_orientation_error_rad])
    best_q = np.zeros((N, J))
    best_e = np.full((N, 2), np.inf)
    todo = np.arange(N)
    for attempt in range(rounds):
        if attempt and np.all(best_e[todo, 0] > GIVE_UP_POSITION_M):
            break  # every pose left is far out of reach: more restarts will not bring it in
        # Most poses solve from a few starts; only the rest pay for all of them.
        M = settings.restarts if attempt else max(8, settings.restarts // 4)
        starts = rng.uniform(lim[:, 0], lim[:, 1], size=(len(todo), M, J))
        if seeds is not None:
            # Half the starts near the seed: the nearest solution is usually next to it.
            sd = np.asarray(seeds, dtype=np.float64).reshape(N, J)[todo]
            near = sd[:, None] + rng.normal(0.0, 0.3, size=(len(todo), M // 2, J))
            starts[:, : M // 2] = np.clip(near, lim[:, 0], lim[:, 1])
            starts[:, 0] = sd
        ik = pk.PseudoInverseIK(
            robot.chain, max_iterations=settings.batch_iterations, retry_configs=torch.from_numpy(starts[0]),
            joint_limits=torch.from_numpy(lim), early_stopping_any_converged=False,
            early_stopping_no_improvement="all", pos_tolerance=bound[0] * 0.2, rot_tolerance=bound[1] * 0.2,
            lr=0.5, enforce_joint_limits=True,
        )
        ik.initial_config = torch.from_numpy(starts)  # per-problem starts (n, M, J)
        sol = ik.solve(pk.Transform3d(matrix=torch.from_numpy(T_target[todo])))
        cand = np.clip(sol.solutions.numpy(), lim[:, 0], lim[:, 1])  # (n, M, J)
        with torch.no_grad():
            Tc = numpy_chain(robot).fk(cand.reshape(-1, J)).reshape(len(todo), M, 4, 4)
        err = np.nan_to_num(pose_error(Tc, T_target[todo][:, None]), nan=np.inf)
        ok = np.all(err <= bound, axis=-1)
        score = err[..., 0] / bound[0] + err[..., 1] / bound[1]
        if seeds is not None:
            dist = np.abs(cand - np.asarray(seeds).reshape(N, J)[todo][:, None]).max(-1)
            score = np.where(ok, dist, 1e6 + score)
        else:
            # No preference given: the solution farthest from its joint limits leaves the most
            # room to track the frames that follow.
            room = np.min(np.minimum(cand - lim[:, 0], lim[:, 1] - cand) / (lim[:, 1] - lim[:, 0]), axis=-1)
            score = np.where(ok, -room, 1e6 + score)
        pick = np.argmin(score, axis=1)
        q = cand[np.arange(len(todo)), pick]
        q = refine(robot, q, T_target[todo], settings.refine_iterations, settings)
        e = pose_error(numpy_chain(robot).fk(q), T_target[todo])
        better = (e[:, 0] / bound[0] + e[:, 1] / bound[1]) < (best_e[todo, 0] / bound[0] + best_e[todo, 1] / bound[1])
        best_q[todo[better]], best_e[todo[better]] = q[better], e[better]
        todo = todo[~np.all(best_e[todo] <= bound, axis=-1)]
        if not len(todo):
            break
    return best_q, best_e



def ik_solutions(robot: Robot, T_base_tool: np.ndarray, starts: int = 64, settings: IKSettings | None = None) -> np.ndarray:
    """Distinct solutions (K, J) for one tool pose (4, 4), from `starts` random starts (K may be 0).

    For choosing among IK branches (elbow up or down, wrist flipped) with a criterion IK does
    not know, such as how the arm looks from the camera (see `placement.start_configuration`).
    """
    import pytorch_kinematics as pk
    import torch

    settings = settings or robot.spec.ik
    T = np.asarray(T_base_tool, dtype=np.float64).reshape(1, 4, 4)
    lim = robot.joint_limits
    bound = np.array([settings.max_position_error_m, settings.max_orientation_error_rad])
    q0 = np.random.default_rng(settings.seed).uniform(lim[:, 0], lim[:, 1], size=(starts, robot.dof))
    ik = pk.PseudoInverseIK(
        robot.chain, max_iterations=settings.batch_iterations, retry_configs=torch.from_numpy(q0),
        joint_limits=torch.from_numpy(lim), early_stopping_any_converged=False, early_stopping_no_improvement="all",
        pos_tolerance=bound[0] * 0.2, rot_tolerance=bound[1] * 0.2, lr=0.5, enforce_joint_limits=True,
    )
    cand = np.clip(ik.solve(pk.Transform3d(matrix=torch.from_numpy(T))).solutions.numpy()[0], lim[:, 0], lim[:, 1])
    cand = refine(robot, cand, np.repeat(T, starts, axis=0), settings.refine_iterations, settings)
    err = np.nan_to_num(pose_error(numpy_chain(robot).fk(cand), T), nan=np.inf)
    cand = cand[np.all(err <= bound, axis=-1)]
    out: list[np.ndarray] = []
    for q in cand:
        if all(np.abs(q - o).max() > 1e-2 for o in out):
            out.append(q)
    return np.array(out).reshape(-1, robot.dof)

def joint_step_bound(settings: IKSettings, T_prev: np.ndarray, T_now: np.ndarray) -> float | np.ndarray:
    """Largest joint change (rad) allowed between two valid frames with targets T_prev, T_now (4, 4),
    or (...) for many pairs (..., 4, 4).

    `max_joint_step_rad` plus the geodesic angle the target turned between them: the joints
    must move at least about that much to follow it (a turn about the tool axis is all one
    wrist joint's), while a flip to another IK branch moves joints by about pi. Without the
    allowance a hand that turns quickly (13-24 degrees between frames on the kitchen clip)
    was marked a flip.
    """
    bound = settings.max_joint_step_rad + pose_error(T_now, T_prev)[..., 1]
    return float(bound) if np.ndim(bound) == 0 else bound


def _polish_around(robot: Robot, q_prev: np.ndarray, T_target: np.ndarray, settings: IKSettings,
                   rng: np.random.Generator, starts: int = 8, spread_rad: float = 0.15,
                   max_step_rad: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The best of `starts` damped least-squares polishes from around q_prev (J,), within a joint
    step of it if any is; returns joints (J,) and error (2,)."""
    lim = robot.joint_limits
    q0 = np.clip(q_prev[None] + rng.normal(0.0, spread_rad, size=(starts, robot.dof)), lim[:, 0], lim[:, 1])
    q0[0] = q_prev
    q = refine(robot, q0, np.repeat(T_target[None], starts, axis=0), 2 * settings.refine_iterations, settings)
    e = pose_error(numpy_chain(robot).fk(q), T_target[None])
    bound = np.array([settings.max_position_error_m, settings.max_orientation_error_rad])
    near = np.max(np.abs(q - q_prev), axis=1) <= (settings.max_joint_step_rad if max_step_rad is None else max_step_rad)
    score = e[:, 0] / bound[0] + e[:, 1] / bound[1] + np.where(np.all(e <= bound, axis=1) & near, 0.0, 1e6)
    k = int(np.argmin(score))
    return q[k], e[k]


def _track_frames(robot: Robot, solver: _Solver, T_target: np.ndarray, q_prev: np.ndarray, settings: IKSettings,
                  bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tracking rows of one frame each from their last good one: PyBullet IK seeded with q_prev
    (M, J) to targets (M, 4, 4), more of its iterations where over the bounds, then a damped
    least-squares polish (the rows still over them, batched); joints (M, J) and errors (M, 2)."""
    q = np.empty_like(q_prev)
    e = np.empty((len(q_prev), 2))
    for i in range(len(q_prev)):
        q[i] = solver.track(T_target[i], q_prev[i], settings.tracking_iterations)
        e[i] = pose_error(solver.tool_pose(q[i]), T_target[i])
        if np.any(e[i] > bound):
            # more PyBullet iterations from where it got to first (a few ms, against tens
            # of ms for the damped least-squares polish)
            q3 = solver.track(T_target[i], q[i], 3 * settings.tracking_iterations)
            e3 = pose_error(solver.tool_pose(q3), T_target[i])
            if e3[0] / bound[0] + e3[1] / bound[1] < e[i, 0] / bound[0] + e[i, 1] / bound[1]:
                q[i], e[i] = q3, e3
    over = np.flatnonzero(np.any(e > bound, axis=1))
    if len(over):
        q[over] = refine(robot, q[over], T_target[over], settings.refine_iterations, settings)
        e[over] = pose_error(numpy_chain(robot).fk(q[over]), T_target[over])
    return q, e


def _invalid_reason(robot: Robot, settings: IKSettings, q: np.ndarray, e: np.ndarray, q_prev: np.ndarray | None,
                    step: float) -> str:
    """Why a frame's solution q (error e) is invalid, "" if it is not: over the bounds, or (with
    the last good frame's q_prev) a joint step over `step`."""
    bound = np.array([settings.max_position_error_m, settings.max_orientation_error_rad])
    if np.any(e > bound):
        return (f"IK error {e[0] * 1000:.2f} mm / {np.rad2deg(e[1]):.2f} deg over the bound "
                f"{bound[0] * 1000:.2f} mm / {settings.max_orientation_error_deg:.2f} deg (target unreachable?)")
    if q_prev is not None and np.max(np.abs(q - q_prev)) > step:
        k = int(np.argmax(np.abs(q - q_prev)))
        return (f"joint {robot.joint_names[k]!r} jumps {abs(q[k] - q_prev[k]):.3f} from the previous frame "
                f"(bound {step:.3f}: {settings.max_joint_step_rad} + the target's turn): a flip")
    return ""


def solve_trajectory(
    robot: Robot,
    T_base_tool: np.ndarray,
    valid: np.ndarray | None = None,
    settings: IKSettings | None = None,
    q_init: np.ndarray | None = None,
    batch_fallback: bool = True,
    init_solves: bool = False,
    resume: IKResult | None = None,
) -> IKResult:
    """Joint trajectory for a tool-pose trajectory.

    Args:
        robot: the robot.
        T_base_tool: (T, 4, 4) target tool poses in the robot base frame.
        valid: (T,) bool, frames that have a target (others are skipped and marked invalid,
            their joints held from the last solved frame).
        settings: IK settings (default: the robot's spec).
        q_init: (J,) configuration preferred for the first frame (e.g. a home pose).
        batch_fallback: where tracking is lost (and a longer polish from the last good frame
            does not recover it), re-solve with batched restarts; False marks the frame invalid
            instead (a quick trajectory, for comparing start configurations).
        init_solves: `q_init` is taken as the first frame's solution where it meets the bounds
            there, without the batched solve (about 0.4 s under load): for a q_init that is an IK
            solution of that frame already (placement's start configurations).
        resume: a quick trajectory (`batch_fallback=False`) of the same targets, valid, settings,
            q_init and init_solves: its frames before its first lost one are kept, since tracking
            with batched fallbacks gives the same frames there; the rest is solved.

    Returns:
        IKResult with joints (T, J), error (T, 2), valid (T,), reason and method per frame.
    """
    settings = settings or robot.spec.ik
    T_target = np.asarray(T_base_tool, dtype=np.float64).reshape(-1, 4, 4)
    n, J = len(T_target), robot.dof
    has = np.ones(n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool).reshape(n)
    bound = np.array([settings.max_position_error_m, settings.max_orientation_error_rad])
    solver = _solver(robot)
    joints = np.zeros((n, J))
    error = np.full((n, 2), np.nan)
    ok = np.zeros(n, dtype=bool)
    reason, method = [""] * n, [""] * n
    q_prev: np.ndarray | None = None  # last valid solution
    t_prev = -1  # its frame
    tracking = False
    seed0 = None if q_init is None else np.asarray(q_init, dtype=np.float64).reshape(1, J)
    rng = np.random.default_rng(settings.seed)
    start = 0
    if resume is not None:
        # up to the first lost frame nothing differs (no fallback ran, the rng is untouched)
        lost = np.flatnonzero(has & ~np.asarray(resume.valid, dtype=bool))
        start = int(lost[0]) if len(lost) else n
        joints[:start], error[:start], ok[:start] = resume.joints[:start], resume.error[:start], resume.valid[:start]
        reason[:start], method[:start] = list(resume.reason[:start]), list(resume.method[:start])
        done = np.flatnonzero(ok[:start])
        if len(done):
            t_prev = int(done[-1])
            q_prev, tracking = joints[t_prev].copy(), bool(ok[start - 1])
    for t in range(start, n):
        if not has[t] or not np.all(np.isfinite(T_target[t])):
            joints[t] = q_prev if q_prev is not None else np.mean(robot.joint_limits, axis=1)
            reason[t], method[t] = "no target (input frame invalid)", "none"
            tracking = False
            continue
        q = None
        step = settings.max_joint_step_rad if q_prev is None else joint_step_bound(settings, T_target[t_prev], T_target[t])
        if q_prev is not None:
            # track from the last good frame, also after frames without a target or a lost frame:
            # the hand has not gone far, and batched restarts cost a hundred times more
            q, e = (v[0] for v in _track_frames(robot, solver, T_target[t][None], q_prev[None], settings, bound))
            if not (np.all(e <= bound) and np.max(np.abs(q - q_prev)) <= step):
                # a longer polish from the last good frame first: cheap, and it stays on its branch
                q2 = refine(robot, q_prev[None], T_target[t][None], 2 * settings.refine_iterations, settings,
                            leash=step + LEASH_SLACK_RAD)[0]
                e2 = pose_error(numpy_chain(robot).fk(q2)[0], T_target[t])
                if np.all(e2 <= bound) and np.max(np.abs(q2 - q_prev)) <= step:
                    q, e = q2, e2
            if np.all(e <= bound) and np.max(np.abs(q - q_prev)) <= step:
                method[t] = "track"
            elif batch_fallback:
                q = None  # tracking lost: re-solve with restarts, seeded with the last good frame
            else:
                method[t] = "track"
        if q is None and tracking:
            # right after a valid frame only a solution near it can be valid (a far one is a
            # flip) and the polish from it has failed: polish from a few starts around it
            q, e = _polish_around(robot, q_prev, T_target[t], settings, rng, max_step_rad=step)
            method[t] = "restarts near"
        if q is None and q_prev is None and init_solves and seed0 is not None:
            e0 = pose_error(numpy_chain(robot).fk(seed0)[0], T_target[t])
            if np.all(e0 <= bound):
                q, e = seed0[0].copy(), e0
                method[t] = "init"
        if q is None:
            seed = q_prev[None] if q_prev is not None else seed0
            qs, es = solve_poses(robot, T_target[t][None], settings, seeds=seed)
            q, e = qs[0], es[0]
            method[t] = "batch"
        joints[t], error[t] = q, e
        reason[t] = _invalid_reason(robot, settings, q, e, q_prev if (tracking or method[t] == "track") else None, step)
        if reason[t]:
            tracking = False
        else:
            ok[t], q_prev, t_prev, tracking = True, q, t, True
    return IKResult(joints=joints, error=error, valid=ok, reason=reason, method=method)


def track_trajectories(robot: Robot, T_base_tool: np.ndarray, valid: np.ndarray, q_init: np.ndarray,
                       settings: IKSettings | None = None) -> list[IKResult]:
    """Quick trajectories for K starts at once, as `solve_trajectory(robot, T_base_tool[k], valid,
    q_init=q_init[k], batch_fallback=False, init_solves=True)` tracks them one by one, but cheaper.

    Placement ranks start configurations and base positions by such trajectories (about 30 a
    clip). Frame by frame, every row takes the longer damped least-squares polish from its last
    good frame in one batched call (six rows cost about what one does: the kitchen clip's 121
    frames 0.15 s, against 0.9 s tracked alone); the rows it misses on the first frame of a lost
    run are tracked as `solve_trajectory` tracks (PyBullet IK, then the polish), and on the
    run's later frames get only the polish, which takes the branch up again once the hand is back
    in its reach. (Tracked with PyBullet on every frame of their runs, the lost rows made the
    kitchen clip's ik step 10.0 s against 6.7 s; the placement chose another base.)
    Where no frame is lost, each row gets what tracking it alone gives: on a 6-joint arm the one
    solution of its branch, to the polish's tolerance (5% of the IK bounds). A row whose q_init
    does not meet the bounds on the first frame with a target is solved by `solve_trajectory`.

    Args:
        T_base_tool: (K, T, 4, 4) each row's targets in its own base frame (rows may be bases).
        valid: (T,) frames with a target.
        q_init: (K, J) each row's first-frame configuration.

    Returns:
        K IKResults, their `method` "init", "track" or "none" (no target).
    """
    settings = settings or robot.spec.ik
    T_target = np.asarray(T_base_tool, dtype=np.float64)
    K, n = T_target.shape[:2]
    J = robot.dof
    has = np.asarray(valid, dtype=bool).reshape(n) & np.all(np.isfinite(T_target), axis=(0, 2, 3))
    q_init = np.asarray(q_init, dtype=np.float64).reshape(K, J)
    bound = np.array([settings.max_position_error_m, settings.max_orientation_error_rad])
    chain, solver = numpy_chain(robot), _solver(robot)
    frames = np.flatnonzero(has)
    out: list[IKResult | None] = [None] * K
    e0 = pose_error(chain.fk(q_init), T_target[:, frames[0]]) if len(frames) else np.zeros((K, 2))
    for k in np.flatnonzero(~np.all(e0 <= bound, axis=1)):
        out[k] = solve_trajectory(robot, T_target[k], valid, settings, q_init=q_init[k], batch_fallback=False,
                                  init_solves=True)
    rows = np.array([k for k in range(K) if out[k] is None], dtype=int)  # tracked together from here
    T_target, e0, m = T_target[rows], e0[rows], len(rows)
    joints = np.zeros((m, n, J))
    error = np.full((m, n, 2), np.nan)
    ok = np.zeros((m, n), dtype=bool)
    reason = [[""] * n for _ in range(m)]
    method = [[""] * n for _ in range(m)]
    q_prev = q_init[rows].copy()
    t_prev = np.full(m, -1)
    lost_run = np.zeros(m, dtype=int)
    every = np.arange(m)
    for t in range(n):
        if not has[t]:
            joints[:, t] = q_prev if t_prev.max(initial=-1) >= 0 else np.mean(robot.joint_limits, axis=1)
            for k in every:
                reason[k][t], method[k][t] = "no target (input frame invalid)", "none"
            continue
        if t == frames[0]:
            q, e, step, how = q_prev.copy(), e0.copy(), np.full(m, np.inf), "init"
        else:
            step, how = joint_step_bound(settings, T_target[every, t_prev], T_target[:, t]), "track"
            q = refine(robot, q_prev, T_target[:, t], 2 * settings.refine_iterations, settings,
                       leash=step + LEASH_SLACK_RAD)
            e = pose_error(chain.fk(q), T_target[:, t])
            # the rows the batch missed, on the first frame of a lost run: tracked as solve_trajectory
            # tracks, from their last good frame (later frames of the run only get the polish)
            missed = np.flatnonzero(~(np.all(e <= bound, axis=1) & (np.max(np.abs(q - q_prev), axis=1) <= step))
                                    & (lost_run == 0))
            if len(missed):
                q[missed], e[missed] = _track_frames(robot, solver, T_target[missed, t], q_prev[missed], settings, bound)
        joints[:, t], error[:, t] = q, e
        for k in every:
            method[k][t] = how
            reason[k][t] = _invalid_reason(robot, settings, q[k], e[k], q_prev[k], step[k])
            if not reason[k][t]:
                ok[k, t], q_prev[k], t_prev[k] = True, q[k], t
                lost_run[k] = 0
            else:
                lost_run[k] += 1
    for i, k in enumerate(rows):
        out[k] = IKResult(joints=joints[i], error=error[i], valid=ok[i], reason=reason[i], method=method[i])
    return out
