"""The five simulated robot tasks: physics for the scene library's props, and the paper's success criteria.

Each task takes a scene built by one of the scripted actions (`embodiswap.robots.sim.actions`,
the same props, sizes and randomisation as the synthetic human demonstrations) and adds what a
robot needs to act in it: collision shapes, joints, dynamic bodies, the grasp, and a criterion
measured from the simulator's state (PAPER.md section 8):

| task  | physics                                                    | success                                   |
|-------|------------------------------------------------------------|-------------------------------------------|
| open  | the drawer (prismatic) or door (revolute) is a jointed link | drawer past 80% of its travel, door past 65 deg |
| close | the same, starting open                                    | the cover touches its base (drawer within 4 mm, door within 2.5 deg) |
| pour  | the cup, its pieces and the vessel are rigid bodies        | more than 80% of the pieces lie in the vessel |
| cut   | the knife's blade and the board are collision shapes       | the blade's edge reaches the board inside the food's footprint |
| place | the object, the table and the target disc are collision shapes | the object stands on the table with the target point under its base |

Episodes start after the grasp (the Therblig segment's start): the gripper already holds the
handle, the cup, the knife or the object. How the grasp is held depends on the controller the
paper names: a force-limited, compliant grasp for the articulated objects (a point constraint with
a force limit pulls the handle towards the gripper and lets it turn in the hand; the arm then yields to where the mechanism
let the handle go, so it follows the drawer's line or the door's arc), and a rigid grasp with a
stop on contact for pour, cut and place.

World frame as in `scene`: z up, the table top at `TABLE_Z`, the actor (and the robot base) at -y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from embodiswap.robots.geometry import invert_pose, make_T, matrix_from_quat, quat_from_matrix, rot_axis, rot_z
from embodiswap.robots.sim.actions import Action
from embodiswap.robots.sim.scene import HIDDEN, TABLE_Z

SIM_VERSION = "4"
"""Changes whenever a task's physics, controller or criterion would give another outcome (cached rollouts rerun)."""

SIM_DT = 1.0 / 240.0
"""Physics step, seconds (PyBullet's default)."""


@dataclass(frozen=True)
class Criterion:
    """The task's success measure at one instant.

    Attributes:
        success: the paper's criterion holds.
        value: the measured quantity (see `unit`).
        unit: what `value` is ("fraction of travel", "deg", "fraction of pieces", "m", ...).
        detail: one line for a person (the value with its threshold).
    """

    success: bool
    value: float
    unit: str
    detail: str


def _pose(pb, client: int, body: int, link: int = -1) -> np.ndarray:
    if link < 0:
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=client)
    else:
        st = pb.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
        pos, orn = st[4], st[5]
    return make_T(matrix_from_quat(np.asarray(orn)), np.asarray(pos))


def _quat(T: np.ndarray) -> list[float]:
    return [float(v) for v in quat_from_matrix(np.asarray(T)[:3, :3])]


def _pos(T: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(T)[:3, 3]]


class SimTask:
    """One task in one PyBullet client (the scene already built by `act.build`).

    Subclasses set `name`, `mode` ("compliant" or "position") and implement the hooks.
    """

    name = ""
    mode = "position"
    stop_on_contact = False

    def __init__(self, act: Action, builder, rng: np.random.Generator) -> None:
        self.act, self.b, self.rng = act, builder, rng
        self.pb, self.client = builder.pb, builder.client
        first = self.pb.getNumBodies(physicsClientId=self.client)
        self.table = self._static_box((1.6, 0.8, 0.02), make_T(t=[0.0, 0.3, TABLE_Z - 0.02]))
        self.build()
        self._hide_from_camera(first)

    def _hide_from_camera(self, first: int) -> None:
        """Make the bodies this task added (collision shapes only) invisible to the renderer.

        PyBullet draws a body without a visual shape from its collision shapes, with a default
        checker texture; the camera would see a checkered table, disc, vessel or cup over the
        scene's own flat-coloured visuals, which the demonstrations (rendered without these
        bodies) never show. An alpha of 0 makes TinyRenderer skip them.
        """
        pb, c = self.pb, self.client
        for i in range(first, pb.getNumBodies(physicsClientId=c)):
            body = pb.getBodyUniqueId(i, physicsClientId=c)
            for link in range(-1, pb.getNumJoints(body, physicsClientId=c)):
                pb.changeVisualShape(body, link, rgbaColor=[1.0, 1.0, 1.0, 0.0], physicsClientId=c)

    # -- helpers -----------------------------------------------------------------------------

    def _static_box(self, half, T: np.ndarray) -> int:
        pb, c = self.pb, self.client
        cs = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(half), physicsClientId=c)
        return pb.createMultiBody(0, cs, -1, _pos(T), _quat(T), physicsClientId=c)

    def _touching(self, a: int, b: int, distance_m: float = 0.001) -> bool:
        return bool(self.pb.getClosestPoints(a, b, distance_m, physicsClientId=self.client))

    def _move(self, body: int, T: np.ndarray) -> None:
        self.pb.resetBasePositionAndOrientation(body, _pos(T), _quat(T), physicsClientId=self.client)

    # -- hooks -------------------------------------------------------------------------------

    def build(self) -> None:
        """Add the physics (collision shapes, joints, dynamic bodies)."""

    def demo_hand(self, u: float) -> np.ndarray:
        """The human demonstration's hand pose at clip phase u (the procedural hand's link frame, world,
        right-handed layout; the episode turns it into the paper's frame G through the keypoints)."""
        return self.act.state(u).T_world_hand

    def attach(self, T_world_hand: np.ndarray) -> None:
        """Grasp: the held part, where the demonstration has it at the start, is attached to the
        hand frame at T_world_hand (the robot's start, with its randomised grasp offset)."""
        raise NotImplementedError

    def hold(self, T_world_hand: np.ndarray) -> None:
        """Before a physics step: the grasp follows the hand to T_world_hand."""
        raise NotImplementedError

    def yielded_hand(self, T_world_hand: np.ndarray) -> np.ndarray:
        """After a move: where the hand is once the arm yields to the mechanism (compliant tasks)."""
        return T_world_hand

    def in_contact(self) -> bool:
        """The held part touches what it must not push into (position mode stops at a new contact)."""
        return False

    def on_contact(self) -> None:
        """A move stopped at a new contact."""

    def criterion(self) -> Criterion:
        """The paper's success criterion, measured now."""
        raise NotImplementedError

    def finished(self) -> bool:
        """The episode cannot go on (a set-down object has been released)."""
        return False

    def sync_visuals(self) -> None:
        """Place the scene's visual bodies where the simulated ones are."""

    def scripted_hand(self, T_world_hand: np.ndarray, u: float, du: float) -> tuple[np.ndarray, float]:
        """The scripted policy's next hand pose from the simulator's state, and the new phase."""
        raise NotImplementedError


# --- open and close ------------------------------------------------------------------------------

OPEN_DRAWER_FRACTION = 0.80
OPEN_DOOR_DEG = 65.0
CLOSED_DRAWER_M = 0.004
CLOSED_DOOR_DEG = 2.5


class ArticulatedTask(SimTask):
    """Open or close the drawer or door of the scene: a jointed link under a force-limited grasp."""

    mode = "compliant"
    opening = True
    grasp_force_n = 120.0
    slip_limit_m = 0.08
    catch_up_s = 0.15  # after a move the arm holds its target while the mechanism catches up

    def build(self) -> None:
        pb, c, act = self.pb, self.client, self.act
        self.kind = act.kind
        if self.kind == "drawer":
            origin, R0, joint, axis = act.front, np.eye(3), pb.JOINT_PRISMATIC, [0.0, -1.0, 0.0]
            self.q_range = (0.0, float(act.travel))
        else:
            origin, R0, joint, axis = act.hinge, np.eye(3), pb.JOINT_REVOLUTE, [0.0, 0.0, -1.0]
            self.q_range = (0.0, float(max(act.q_end, np.deg2rad(95.0)) + np.deg2rad(5.0)))
        self.T_world_joint = make_T(R0, origin)
        cs = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.02, 0.02, 0.02], physicsClientId=c)
        self.mech = pb.createMultiBody(
            baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=-1, basePosition=_pos(self.T_world_joint),
            baseOrientation=_quat(self.T_world_joint), linkMasses=[1.5], linkCollisionShapeIndices=[cs],
            linkVisualShapeIndices=[-1], linkPositions=[[0, 0, 0]], linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0], linkJointTypes=[joint], linkJointAxis=[axis], physicsClientId=c,
        )
        pb.setCollisionFilterGroupMask(self.mech, 0, 0, 0, physicsClientId=c)
        pb.changeDynamics(self.mech, 0, jointLowerLimit=self.q_range[0], jointUpperLimit=self.q_range[1],
                          linearDamping=0.5, angularDamping=0.5, physicsClientId=c)
        # joint friction: a velocity motor with a small force holds the part still unless pulled
        friction = 3.0 if self.kind == "drawer" else 0.6
        pb.setJointMotorControl2(self.mech, 0, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=friction, physicsClientId=c)
        q0 = float(act._q(0.0))
        pb.resetJointState(self.mech, 0, q0, physicsClientId=c)
        self.constraint = None
        self.lost = ""

    def q(self) -> float:
        """The joint value now (metres for a drawer, radians for a door)."""
        return float(self.pb.getJointState(self.mech, 0, physicsClientId=self.client)[0])

    def T_world_part(self, q: float | None = None) -> np.ndarray:
        """Pose of the moving part at joint value q (now, by default)."""
        q = self.q() if q is None else q
        if self.kind == "drawer":
            return make_T(t=self.act.front - np.array([0.0, q, 0.0]))
        return make_T(rot_z(-q), self.act.hinge)

    def attach(self, T_world_hand: np.ndarray) -> None:
        pb, c = self.pb, self.client
        self.T_part_hand = invert_pose(self.T_world_part()) @ T_world_hand
        # A point constraint: the compliant grasp pulls the handle with a bounded force and lets it
        # turn in the hand (a door's handle rotates with the door whatever orientation is asked).
        self.constraint = pb.createConstraint(
            self.mech, 0, -1, -1, pb.JOINT_POINT2POINT, [0, 0, 0],
            parentFramePosition=_pos(self.T_part_hand), childFramePosition=_pos(T_world_hand), physicsClientId=c,
        )
        pb.changeConstraint(self.constraint, maxForce=self.grasp_force_n, physicsClientId=c)

    def hold(self, T_world_hand: np.ndarray) -> None:
        if self.constraint is None:
            return
        self.pb.changeConstraint(self.constraint, jointChildPivot=_pos(T_world_hand), maxForce=self.grasp_force_n,
                                 physicsClientId=self.client)

    def yielded_hand(self, T_world_hand: np.ndarray) -> np.ndarray:
        if self.constraint is None:
            return T_world_hand
        held = self.T_world_part() @ self.T_part_hand
        slip = float(np.linalg.norm(held[:3, 3] - T_world_hand[:3, 3]))
        if slip > self.slip_limit_m:
            self.pb.removeConstraint(self.constraint, physicsClientId=self.client)
            self.constraint = None
            self.lost = f"the grasp slipped off the handle ({slip * 100:.1f} cm from the gripper)"
            return T_world_hand
        return held

    def criterion(self) -> Criterion:
        q = self.q()
        if self.kind == "drawer":
            frac = q / self.act.travel
            if self.opening:
                return Criterion(frac >= OPEN_DRAWER_FRACTION, frac, "fraction of travel",
                                 f"drawer open {frac * 100:.0f}% of its travel (success past {OPEN_DRAWER_FRACTION * 100:.0f}%)")
            return Criterion(q <= CLOSED_DRAWER_M, q, "m", f"drawer {q * 1000:.0f} mm from shut (success within {CLOSED_DRAWER_M * 1000:.0f} mm)")
        deg = float(np.rad2deg(q))
        if self.opening:
            return Criterion(deg >= OPEN_DOOR_DEG, deg, "deg", f"door open {deg:.0f} deg (success past {OPEN_DOOR_DEG:.0f} deg)")
        return Criterion(deg <= CLOSED_DOOR_DEG, deg, "deg", f"door open {deg:.1f} deg (success within {CLOSED_DOOR_DEG} deg of shut)")

    def finished(self) -> bool:
        return self.constraint is None

    def sync_visuals(self) -> None:
        self.b.place(self.act.moving, self.T_world_part())

    def scripted_hand(self, T_world_hand: np.ndarray, u: float, du: float) -> tuple[np.ndarray, float]:
        lo, hi = self.q_range
        goal = (0.92 * self.act.travel if self.kind == "drawer" else np.deg2rad(80.0)) if self.opening else lo
        span = self.act.travel if self.kind == "drawer" else self.act.q_end
        q = self.q()
        step = float(np.clip(goal - q, -1.5 * span * du, 1.5 * span * du))
        return self.T_world_part(float(np.clip(q + step, lo, hi))) @ self.T_part_hand, min(1.0, u + du)


class OpenTask(ArticulatedTask):
    name = "open"
    opening = True


class CloseTask(ArticulatedTask):
    name = "close"
    opening = False


# --- pour ----------------------------------------------------------------------------------------

POUR_FRACTION = 0.80


def _ring(pb, c, radius: float, height: float, wall: float, n: int, floor_radius: float, floor_h: float):
    """Collision shape of an open cylinder: a floor and n wall boxes (a compound, base at z = 0)."""
    types, half, pos, orn = [pb.GEOM_CYLINDER], [[0, 0, 0]], [[0, 0, floor_h / 2]], [[0, 0, 0, 1]]
    radii, lengths = [floor_radius], [floor_h]
    chord = 2 * np.pi * radius / n * 0.6
    for k in range(n):
        a = 2 * np.pi * k / n
        types.append(pb.GEOM_BOX)
        half.append([wall / 2, chord, height / 2])
        pos.append([(radius - wall / 2) * np.cos(a), (radius - wall / 2) * np.sin(a), height / 2])
        orn.append(_quat(make_T(rot_z(a))))
        radii.append(0.0)
        lengths.append(0.0)
    return pb.createCollisionShapeArray(types, radii=radii, halfExtents=half, lengths=lengths,
                                        collisionFramePositions=pos, collisionFrameOrientations=orn, physicsClientId=c)


class PourTask(SimTask):
    """Tilt the held cup over the vessel until its pieces (rigid bodies) have fallen in."""

    name = "pour"
    stop_on_contact = True

    def build(self) -> None:
        pb, c, act = self.pb, self.client, self.act
        self.vessel = pb.createMultiBody(
            0, _ring(pb, c, act.vessel_r, act.vessel_h, 0.006, 20, act.vessel_r, 0.008), -1,
            _pos(make_T(t=act.vessel_c)), physicsClientId=c)
        cup_cs = _ring(pb, c, act.cup_r, act.cup_h, 0.004, 14, 0.85 * act.cup_r, 0.008)
        self.cup = pb.createMultiBody(0.15, cup_cs, -1, list(HIDDEN), physicsClientId=c)
        piece_cs = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[act.piece_half] * 3, physicsClientId=c)
        self.pieces = [pb.createMultiBody(0.004, piece_cs, -1, [0.0, 0.0, -50.0 - k], physicsClientId=c)
                       for k in range(len(act.pieces))]
        for body in [self.cup, *self.pieces]:
            pb.changeDynamics(body, -1, lateralFriction=0.5, restitution=0.05, physicsClientId=c)
        self.constraint = None
        # The demonstration's cup may start with its base below the table top (the human clip's
        # table hides it); a robot cannot do that, so its path is lifted until the base clears.
        us = np.linspace(0.0, 1.0, 41)
        lowest = min(self._cup_base_z(act._cup_pose(u)[1]) for u in us)
        self.lift_m = max(0.0, TABLE_Z + 0.012 - lowest)

    def _cup_base_z(self, T_cup: np.ndarray) -> float:
        """Lowest point of the cup's base rim (world z)."""
        a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        rim = np.stack([self.act.cup_r * np.cos(a), self.act.cup_r * np.sin(a), np.zeros(16), np.ones(16)], axis=1)
        return float(np.min((rim @ T_cup.T)[:, 2]))

    def demo_cup(self, u: float) -> np.ndarray:
        """The demonstration's cup pose at phase u, lifted clear of the table."""
        T = self.act._cup_pose(u)[1].copy()
        T[2, 3] += self.lift_m
        return T

    def demo_hand(self, u: float) -> np.ndarray:
        return self.demo_cup(u) @ invert_pose(self.act.T_hand_cup)

    def attach(self, T_world_hand: np.ndarray) -> None:
        pb, c, act = self.pb, self.client, self.act
        T_cup = self.demo_cup(0.0)  # the cup where the demonstration has it; the grasp is the robot's
        self.T_hand_cup = invert_pose(T_world_hand) @ T_cup
        self._move(self.cup, T_cup)
        for k, body in enumerate(self.pieces):
            p = T_cup[:3, :3] @ act.piece_in_cup[k] + T_cup[:3, 3]
            self._move(body, make_T(T_cup[:3, :3] @ act.piece_rot[k], p))
        self.constraint = pb.createConstraint(self.cup, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                              _pos(T_cup), [0, 0, 0, 1], _quat(T_cup), physicsClientId=c)
        pb.changeConstraint(self.constraint, maxForce=300.0, physicsClientId=c)

    def hold(self, T_world_hand: np.ndarray) -> None:
        T_cup = T_world_hand @ self.T_hand_cup
        self.pb.changeConstraint(self.constraint, jointChildPivot=_pos(T_cup), jointChildFrameOrientation=_quat(T_cup),
                                 maxForce=300.0, physicsClientId=self.client)

    def in_contact(self) -> bool:
        return self._touching(self.cup, self.vessel) or self._touching(self.cup, self.table)

    def counts(self) -> tuple[int, int]:
        """(pieces in the vessel, pieces on the table outside it)."""
        act = self.act
        inside = spilled = 0
        for body in self.pieces:
            p = _pose(self.pb, self.client, body)[:3, 3]
            r = float(np.linalg.norm(p[:2] - act.vessel_c[:2]))
            if r < act.vessel_r - 0.003 and TABLE_Z - 0.01 < p[2] < TABLE_Z + act.vessel_h + 0.005:
                inside += 1
            elif p[2] < TABLE_Z + 0.03:
                spilled += 1
        return inside, spilled

    def criterion(self) -> Criterion:
        inside, spilled = self.counts()
        n = len(self.pieces)
        frac = inside / n
        return Criterion(frac > POUR_FRACTION, frac, "fraction of pieces",
                         f"{inside} of {n} pieces in the vessel, {spilled} spilled (success: more than {POUR_FRACTION * 100:.0f}%)")

    def sync_visuals(self) -> None:
        self.b.place(self.act.cup, _pose(self.pb, self.client, self.cup))
        for vis, body in zip(self.act.pieces, self.pieces):
            self.b.place(vis, _pose(self.pb, self.client, body))

    def scripted_hand(self, T_world_hand: np.ndarray, u: float, du: float) -> tuple[np.ndarray, float]:
        if u >= 1.0:  # past the demonstration's end: tilt on (about the hand's forearm axis) to empty the cup
            self.extra_tilt = min(getattr(self, "extra_tilt", 0.0) + np.deg2rad(10.0), np.deg2rad(40.0))
        u = min(1.0, u + du)
        T_hand = self.demo_cup(u) @ invert_pose(self.act.T_hand_cup)
        T_hand[:3, :3] = rot_axis(T_hand[:3, 0], -getattr(self, "extra_tilt", 0.0)) @ T_hand[:3, :3]
        return T_hand @ self.act.T_hand_cup @ invert_pose(self.T_hand_cup), u


# --- cut -----------------------------------------------------------------------------------------

CUT_EDGE_M = 0.003


class CutTask(SimTask):
    """Bring the held knife down through the food until its edge meets the board."""

    name = "cut"
    stop_on_contact = True

    def build(self) -> None:
        pb, c, act = self.pb, self.client, self.act
        self.board = self._static_box(act.board_half, make_T(t=act.board_c + np.array([0, 0, act.board_half[2]])))
        b0, b1, bh = act.blade
        cs = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[(b1 - b0) / 2, 0.001, bh / 2],
                                     collisionFramePosition=[(b0 + b1) / 2, 0, 0.006 - bh / 2], physicsClientId=c)
        self.blade = pb.createMultiBody(0, cs, -1, list(HIDDEN), physicsClientId=c)
        pb.setCollisionFilterGroupMask(self.blade, -1, 0, 0, physicsClientId=c)
        self.T_world_knife = None

    def attach(self, T_world_hand: np.ndarray) -> None:
        T_knife = dict(self.act.state(0.0).poses)[self.act.knife]
        self.T_hand_knife = invert_pose(T_world_hand) @ T_knife
        self.hold(T_world_hand)

    def hold(self, T_world_hand: np.ndarray) -> None:
        self.T_world_knife = T_world_hand @ self.T_hand_knife
        self._move(self.blade, self.T_world_knife)

    def in_contact(self) -> bool:
        return self._touching(self.blade, self.board)

    def edge_points(self, n: int = 25) -> np.ndarray:
        """(n, 3) points along the blade's edge, world frame."""
        b0, b1, _ = self.act.blade
        x = np.linspace(b0, b1, n)
        local = np.stack([x, np.zeros(n), np.full(n, -self.act.edge_below_origin), np.ones(n)], axis=1)
        return (local @ self.T_world_knife.T)[:, :3]

    def criterion(self) -> Criterion:
        act = self.act
        pts = self.edge_points()
        over = ((pts[:, 0] >= act.food_x[0]) & (pts[:, 0] <= act.food_x[1])
                & (np.abs(pts[:, 1] - act.food_y) <= act.food_half_depth))
        height = float(np.min(pts[over, 2]) - act.board_top) if over.any() else float("inf")
        food = act.food_h
        if not np.isfinite(height):
            detail = "the blade is not over the food"
        else:
            detail = f"blade edge {height * 1000:.0f} mm above the board over the food ({food * 1000:.0f} mm tall; success within {CUT_EDGE_M * 1000:.0f} mm)"
        return Criterion(height <= CUT_EDGE_M, height, "m", detail)

    def sync_visuals(self) -> None:
        self.b.place(self.act.knife, self.T_world_knife)
        state = self.act.state(1.0 if self.criterion().success else 0.0)
        for body, T in state.poses:
            if body == self.act.food_b:
                self.b.place(body, T)

    def scripted_hand(self, T_world_hand: np.ndarray, u: float, du: float) -> tuple[np.ndarray, float]:
        u2 = min(1.0, u + du)
        T_knife = dict(self.act.state(u2).poses)[self.act.knife].copy()
        if u2 >= 1.0:  # past the demonstration's end: keep pressing down until the board stops the blade
            T_knife[2, 3] = self.T_world_knife[2, 3] - 0.01
        return T_knife @ invert_pose(self.T_hand_knife), u2


# --- place ---------------------------------------------------------------------------------------

PLACE_TOUCH_M = 0.006
PLACE_UPRIGHT_DEG = 20.0


class PlaceTask(SimTask):
    """Set the held object down with the target point under its base."""

    name = "place"
    stop_on_contact = True

    def build(self) -> None:
        pb, c, act = self.pb, self.client, self.act
        self.disc = pb.createMultiBody(
            0, pb.createCollisionShape(pb.GEOM_CYLINDER, radius=act.disc_r, height=0.004, collisionFramePosition=[0, 0, 0.002],
                                       physicsClientId=c), -1, _pos(make_T(t=act.disc_c)), physicsClientId=c)
        h = act.obj_h
        if act.kind == "box":
            cs = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[act.half_w, act.half_w, h / 2], collisionFramePosition=[0, 0, h / 2], physicsClientId=c)
        else:
            cs = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=act.half_w, height=h, collisionFramePosition=[0, 0, h / 2], physicsClientId=c)
        self.proxy = pb.createMultiBody(0, cs, -1, list(HIDDEN), physicsClientId=c)
        pb.setCollisionFilterGroupMask(self.proxy, -1, 0, 0, physicsClientId=c)
        self.released = False

    def attach(self, T_world_hand: np.ndarray) -> None:
        self.T_hand_obj = invert_pose(T_world_hand) @ dict(self.act.state(0.0).poses)[self.act.obj]
        self.hold(T_world_hand)

    def hold(self, T_world_hand: np.ndarray) -> None:
        if self.released:
            return
        self.T_world_obj = T_world_hand @ self.T_hand_obj
        self._move(self.proxy, self.T_world_obj)

    def in_contact(self) -> bool:
        return self._touching(self.proxy, self.table) or self._touching(self.proxy, self.disc)

    def on_contact(self) -> None:
        self.released = True  # set down: the gripper lets go

    def criterion(self) -> Criterion:
        act = self.act
        T = self.T_world_obj
        d = float(np.linalg.norm(T[:2, 3] - act.target_point[:2]))
        bottom = float(T[2, 3] - act.target_point[2])
        tilt = float(np.rad2deg(np.arccos(np.clip(T[2, 2], -1.0, 1.0))))
        ok = d <= act.half_w and abs(bottom) <= PLACE_TOUCH_M and tilt <= PLACE_UPRIGHT_DEG
        where = "on the table" if abs(bottom) <= PLACE_TOUCH_M else f"{bottom * 1000:.0f} mm above the target's surface"
        return Criterion(ok, d, "m", f"object {d * 100:.1f} cm from the target point, {where}, tilted {tilt:.0f} deg "
                                     f"(success: within its base radius {act.half_w * 100:.1f} cm, touching, upright)")

    def finished(self) -> bool:
        return self.released

    def sync_visuals(self) -> None:
        self.b.place(self.act.obj, self.T_world_obj)

    def scripted_hand(self, T_world_hand: np.ndarray, u: float, du: float) -> tuple[np.ndarray, float]:
        u2 = min(1.0, u + du)
        T_obj = dict(self.act.state(u2).poses)[self.act.obj].copy()
        if u2 >= 1.0:  # lower onto the target until the table stops it
            T_obj[2, 3] = self.T_world_obj[2, 3] - 0.01
        return T_obj @ invert_pose(self.T_hand_obj), u2


SIM_TASKS: dict[str, type[SimTask]] = {t.name: t for t in (OpenTask, CloseTask, PourTask, CutTask, PlaceTask)}
"""The simulated tasks by name (the same names as the synthetic actions)."""
