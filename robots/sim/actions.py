"""The five scripted actions of the synthetic source: props, hand motion, object motion.

Each action follows the paper's boundaries (PAPER.md section 5): the clip starts when the
tool object is already grasped and ends when the action's post-condition holds (drawer past
80% of its travel or door past 65 degrees for open; shut for close; the pieces in the vessel
for pour; the knife through the object for cut; the object on the target for place).

An action is built once (`build`) and then asked for the state at a clip phase u in [0, 1]
(`state`). Poses are in the right-handed layout of `embodiswap.robots.sim.scene`; the caller mirrors them
for a left hand. Motion is kinematic: objects move with the hand, nothing is simulated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from embodiswap.robots.geometry import frame_from_xz, make_T, rot_axis, rot_z
from embodiswap.robots.hand import HandShape, blend_poses
from embodiswap.robots.sim.scene import (
    TABLE_Z,
    Builder,
    add_distractors,
    bowl_mesh,
    cup_mesh,
    jitter,
    phase,
    smoothstep,
)

UP = np.array([0.0, 0.0, 1.0])
WOODS = np.array([[0.80, 0.66, 0.48], [0.92, 0.92, 0.90], [0.45, 0.32, 0.22], [0.60, 0.62, 0.65], [0.35, 0.45, 0.55]])
HANDLE_METAL = np.array([[0.75, 0.75, 0.78], [0.2, 0.2, 0.2], [0.8, 0.7, 0.4]])
VESSEL_COLOURS = np.array([[0.95, 0.95, 0.93], [0.2, 0.35, 0.6], [0.8, 0.3, 0.2], [0.3, 0.3, 0.32], [0.9, 0.8, 0.4]])
PIECE_COLOURS = np.array([[0.98, 0.98, 0.96], [0.95, 0.85, 0.30], [0.90, 0.45, 0.20], [0.35, 0.65, 0.25]])


@dataclass
class FrameState:
    """What one frame shows, in the right-handed layout.

    Attributes:
        T_world_hand: (4, 4) hand pose.
        angles: (5, 4) finger angles.
        poses: (body id, (4, 4) pose) of every prop that moves.
        progress: named scalars of the action's progress (drawer opening in metres, ...).
    """

    T_world_hand: np.ndarray
    angles: np.ndarray
    poses: list[tuple[int, np.ndarray]] = field(default_factory=list)
    progress: dict[str, float] = field(default_factory=dict)


def time_warp(rng: np.random.Generator):
    """A random monotone map of [0, 1] onto itself: the action speeds up and slows down."""
    a1, a2 = rng.uniform(-0.5, 0.5), rng.uniform(-0.25, 0.25)

    def warp(u: float) -> float:
        w = u + a1 * np.sin(2 * np.pi * u) / (2 * np.pi) + a2 * np.sin(4 * np.pi * u) / (4 * np.pi)
        return float(np.clip(w, 0.0, 1.0))

    return warp


def wobble(rng: np.random.Generator, amplitude: float):
    """Smooth small (3,) offsets over the clip, zero at both ends (metres or radians)."""
    freq = rng.uniform(0.7, 2.0, 3)
    ph = rng.uniform(0, 2 * np.pi, 3)
    amp = rng.uniform(0.3, 1.0, 3) * amplitude

    def f(u: float) -> np.ndarray:
        return amp * np.sin(2 * np.pi * freq * u + ph) * np.sin(np.pi * u)

    return f


def grip(u: float, weights: dict[str, float], settle: float = 0.12, flutter: float = 0.0) -> np.ndarray:
    """Finger angles holding a grasp: the fingers finish closing over the first `settle` of
    the clip (the grasp has just happened), then hold with a little tightening and easing."""
    closed = phase(u, 0.0, settle)
    w = {k: v * (0.85 + 0.15 * closed) for k, v in weights.items()}
    w["open"] = w.get("open", 0.0) + 0.15 * (1.0 - closed)
    return blend_poses(w) * (1.0 + flutter * np.sin(2 * np.pi * 1.3 * u))


def overhand_grip(bar: np.ndarray, into: np.ndarray, shape: HandShape, pitch: float) -> np.ndarray:
    """Hand pose hooking a horizontal bar from above: fingers forward-down, back of hand up.

    Args:
        bar: (3,) centre of the bar.
        into: (3,) horizontal direction from the bar into the furniture front.
        shape: the hand (for its size).
        pitch: how far the fingers point down, radians.
    """
    into = np.asarray(into, float) / np.linalg.norm(into)
    x = into * np.cos(pitch) - UP * np.sin(pitch)
    z = into * np.sin(pitch) + UP * np.cos(pitch)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    wrist = bar - x * 0.100 * shape.scale + z * 0.020 * shape.scale
    return make_T(R, wrist)


def side_grip_rotation(forward: np.ndarray) -> np.ndarray:
    """Hand rotation with fingers along `forward`, thumb up, palm facing the actor's left."""
    x = np.asarray(forward, float) / np.linalg.norm(forward)
    y = UP - np.dot(UP, x) * x
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


class Action:
    """Base of the scripted actions; subclasses set `name` and implement build and state."""

    name = ""

    def __init__(self, rng: np.random.Generator, shape: HandShape) -> None:
        self.rng, self.shape = rng, shape
        self.warp = time_warp(rng)
        self.flutter = float(rng.uniform(0.0, 0.05))  # the grip eases and tightens a little
        self.target_point: np.ndarray | None = None
        self.keep_out: list[tuple[float, float, float]] = []
        self.props: dict = {}
        self.prop_names: dict[int, str] = {}  # body id -> name, for the props that move

    def build(self, b: Builder) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def state(self, u: float) -> FrameState:  # pragma: no cover - interface
        raise NotImplementedError

    def focus(self) -> np.ndarray:
        """Where the actor's head is set up to look: the middle of the hand's path (world,
        right-handed layout), so the hand stays at arm's length from start to end."""
        return np.mean([self.state(u).T_world_hand[:3, 3] for u in (0.0, 0.5, 1.0)], axis=0)


# --- open / close: a drawer that slides or a door that swings -------------------------------


class _Articulated(Action):
    opening = True

    def build(self, b: Builder) -> None:
        rng = self.rng
        self.kind = "drawer" if rng.random() < 0.5 else "door"
        wood, metal = jitter(rng, WOODS), jitter(rng, HANDLE_METAL, 0.03)
        inner = tuple(0.6 * c for c in wood)
        t = 0.012
        if self.kind == "drawer":
            W, D, H = rng.uniform(0.34, 0.44), rng.uniform(0.20, 0.26), rng.uniform(0.15, 0.21)
        else:
            W, D, H = rng.uniform(0.20, 0.26), rng.uniform(0.24, 0.30), rng.uniform(0.24, 0.32)
        xc, yf = rng.uniform(-0.04, 0.06), rng.uniform(0.20, 0.27) + (0.06 if self.kind == "door" else 0.0)
        self.props.update(kind=self.kind, width_m=W, depth_m=D, height_m=H)
        self.keep_out.append((xc, yf + D / 2, max(W, D) / 2 + 0.05))
        # carcass: origin at the bottom centre of its front face
        carcass = [
            ("box", wood, (W / 2, D / 2, t / 2), (0, D / 2, t / 2)),
            ("box", wood, (W / 2, D / 2, t / 2), (0, D / 2, H - t / 2)),
            ("box", wood, (t / 2, D / 2, H / 2), (-W / 2 + t / 2, D / 2, H / 2)),
            ("box", wood, (t / 2, D / 2, H / 2), (W / 2 - t / 2, D / 2, H / 2)),
            ("box", inner, (W / 2, t / 2, H / 2), (0, D - t / 2, H / 2)),
        ]
        b.body(carcass, make_T(t=[xc, yf, TABLE_Z]))
        bar_len = rng.uniform(0.07, 0.12)
        bar = [
            ("cylinder", metal, (0.0065, bar_len), (0, -0.03, 0), rot_axis([0, 1, 0], np.pi / 2)),
            ("box", metal, (0.005, 0.015, 0.005), (-bar_len / 2 + 0.01, -0.015, 0)),
            ("box", metal, (0.005, 0.015, 0.005), (bar_len / 2 - 0.01, -0.015, 0)),
        ]
        if self.kind == "drawer":
            fh, dd = H - 2 * t - 0.006, D - 0.03
            self.travel = 0.85 * dd
            front_colour = jitter(rng, WOODS)
            drawer = [
                ("box", front_colour, (W / 2 - t - 0.003, 0.009, fh / 2), (0, 0.009, 0)),
                ("box", inner, (W / 2 - t - 0.01, dd / 2, 0.004), (0, dd / 2, -fh / 2 + 0.01)),
                ("box", inner, (0.005, dd / 2, fh / 2 - 0.02), (-W / 2 + t + 0.012, dd / 2, -0.015)),
                ("box", inner, (0.005, dd / 2, fh / 2 - 0.02), (W / 2 - t - 0.012, dd / 2, -0.015)),
                ("box", inner, (W / 2 - t - 0.01, 0.005, fh / 2 - 0.02), (0, dd, -0.015)),
            ] + bar
            self.front = np.array([xc, yf, TABLE_Z + H / 2])  # drawer origin when shut
            self.moving = b.body(drawer)
            self.prop_names[self.moving] = "drawer"
            self.q_end = float(rng.uniform(0.85, 0.98)) * self.travel
        else:
            dw, dh = W - 0.006, H - 0.006
            # door frame at the hinge (left edge for a right hand), panel along +x
            bx = dw - rng.uniform(0.035, 0.05)
            door = [("box", jitter(rng, WOODS), (dw / 2, 0.008, dh / 2), (dw / 2, -0.008, 0))]
            door += [(k, c, s, (o[0] + bx, o[1] - 0.016, o[2] + dh * 0.2), *r) for k, c, s, o, *r in bar]
            door.append(("box", inner, (W / 2 - t, D / 2 - t, 0.005), (dw / 2, D / 2, 0)))  # shelf seen inside
            self.hinge = np.array([xc - W / 2 + 0.003, yf, TABLE_Z + H / 2])
            self.bar_local = np.array([bx, -0.046, dh * 0.2])
            self.moving = b.body(door[:1] + door[1:-1])
            self.prop_names[self.moving] = "door"
            b.body(door[-1:], make_T(t=[xc - W / 2 + 0.003, yf, TABLE_Z + H / 2]))
            self.q_end = float(np.deg2rad(rng.uniform(70, 95)))
        self.pitch = rng.uniform(np.deg2rad(10), np.deg2rad(30))
        self.yaw_jitter = rng.uniform(-0.15, 0.15)
        self.hand_wobble = wobble(rng, 0.05)
        self.grip = rng.uniform(0.6, 0.9)
        add_distractors(b, rng, self.keep_out)

    def _q(self, u: float) -> float:
        s = smoothstep(self.warp(u))
        return self.q_end * (s if self.opening else 1.0 - s)

    def handle(self, u: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
        """Pose of the moving part, the bar's centre, the direction into the front, progress."""
        q = self._q(u)
        if self.kind == "drawer":
            T_obj = make_T(t=self.front - np.array([0.0, q, 0.0]))
            bar = T_obj[:3, 3] + np.array([0.0, -0.03, 0.0])
            into = np.array([0.0, 1.0, 0.0])
            progress = {"drawer_opening_m": q, "drawer_travel_m": self.travel}
        else:
            T_obj = make_T(rot_z(-q), self.hinge)
            bar = T_obj[:3, :3] @ self.bar_local + self.hinge
            into = T_obj[:3, :3] @ np.array([0.0, 1.0, 0.0])
            progress = {"door_angle_deg": float(np.rad2deg(q))}
        return T_obj, bar, into, progress

    def state(self, u: float) -> FrameState:
        T_obj, bar, into, progress = self.handle(u)
        into = rot_z(self.yaw_jitter) @ into
        T_hand = overhand_grip(bar, into, self.shape, self.pitch)
        T_hand[:3, :3] = rot_axis(T_hand[:3, 1], self.hand_wobble(u)[0]) @ T_hand[:3, :3]
        angles = grip(u, {"hook": self.grip, "power": 1 - self.grip}, flutter=self.flutter)
        return FrameState(T_hand, angles, [(self.moving, T_obj)], progress)


class Open(_Articulated):
    """Pull a drawer open, or swing a hinged door open (past 65 degrees)."""

    name = "open"
    opening = True


class Close(_Articulated):
    """Push an open drawer shut, or swing an open door shut."""

    name = "close"
    opening = False


# --- pour: a cup tilts over a bowl or pan, its pieces fall in ---------------------------------


class Pour(Action):
    """Carry a cup of small pieces over a vessel and tilt it until they have fallen in."""

    name = "pour"

    def build(self, b: Builder) -> None:
        rng, s = self.rng, self.shape.scale
        self.cup_r, self.cup_h = rng.uniform(0.030, 0.038), rng.uniform(0.08, 0.10)
        cup_colour = jitter(rng, VESSEL_COLOURS)
        self.cup = b.body([("mesh", cup_colour, cup_mesh(self.cup_r, self.cup_h))])
        self.prop_names[self.cup] = "cup"
        vessel = ("bowl", "pan", "tray")[int(rng.choice(3, p=[0.5, 0.3, 0.2]))]
        self.vessel_c = np.array([rng.uniform(-0.10, -0.03), rng.uniform(0.10, 0.2), TABLE_Z])
        if vessel == "tray":  # pybullet_data's textured tray, 21 cm square, walls 4.5 cm
            self.vessel_r, vh = 0.09, 0.045
            b.urdf("tray/traybox.urdf", make_T(rot_z(rng.uniform(-0.3, 0.3)), self.vessel_c + [0, 0, 0.0043]), scale=0.35)
        else:
            self.vessel_r = rng.uniform(0.075, 0.095) if vessel == "bowl" else rng.uniform(0.09, 0.11)
            vh = rng.uniform(0.05, 0.07) if vessel == "bowl" else 0.035
            parts = [("mesh", jitter(rng, VESSEL_COLOURS), bowl_mesh(self.vessel_r, vh))]
            if vessel == "pan":
                parts = [("mesh", (0.22, 0.22, 0.24), bowl_mesh(self.vessel_r, vh, 0.004))]
                parts.append(("box", (0.1, 0.1, 0.1), (0.07, 0.012, 0.008), (-self.vessel_r - 0.06, 0, vh - 0.01)))
            b.body(parts, make_T(t=self.vessel_c))
        self.floor_z = TABLE_Z + 0.008
        self.vessel_kind, self.vessel_h = vessel, vh
        self.target_point = self.vessel_c + np.array([0, 0, vh * 0.5])
        self.keep_out.append((self.vessel_c[0], self.vessel_c[1], self.vessel_r + 0.03))
        # pieces: small cubes resting in the cup, released one by one as it tilts
        n = int(rng.integers(6, 11))
        colour = jitter(rng, PIECE_COLOURS, 0.03)
        self.piece_half = rng.uniform(0.006, 0.009)
        self.pieces = [b.body([("box", colour, (self.piece_half,) * 3)]) for _ in range(n)]
        self.prop_names.update({body: f"piece{i}" for i, body in enumerate(self.pieces)})
        ang, rad = rng.uniform(0, 2 * np.pi, n), np.sqrt(rng.uniform(0, 1, n)) * (self.cup_r - 0.012)
        lvl = 0.012 + self.piece_half + np.arange(n) // 4 * 2.1 * self.piece_half
        self.piece_in_cup = np.stack([rad * np.cos(ang), rad * np.sin(ang), lvl], axis=1)
        self.piece_rot = [rot_axis(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(n)]
        la, lr = rng.uniform(0, 2 * np.pi, n), np.sqrt(rng.uniform(0, 1, n)) * 0.45 * self.vessel_r
        self.piece_land = np.stack(
            [self.vessel_c[0] + lr * np.cos(la), self.vessel_c[1] + lr * np.sin(la), np.full(n, self.floor_z + self.piece_half)],
            axis=1,
        )
        self.release_tilt = np.sort(rng.uniform(np.deg2rad(65), np.deg2rad(100), n))
        self.tilt_end = rng.uniform(np.deg2rad(105), np.deg2rad(125))
        # hand: side grip, cup across the palm; start a little lifted to the right of the vessel
        yaw = rng.uniform(-0.2, 0.25)
        self.R0 = side_grip_rotation(rot_z(yaw) @ np.array([0.0, 1.0, 0.0]))
        # the cup's axis runs along the hand's y (towards the thumb): upright in the side grip
        R_hand_cup = np.stack([np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0])], axis=1)
        self.T_hand_cup = make_T(R_hand_cup, np.array([0.066 * s, -0.55 * self.cup_h, -(0.013 * s + self.cup_r + 0.002)]))
        cup_start = np.array([rng.uniform(0.10, 0.16), rng.uniform(0.0, 0.08), TABLE_Z + rng.uniform(0.03, 0.07)])
        lip = self.vessel_c + np.array([self.vessel_r * rng.uniform(0.4, 0.7), rng.uniform(-0.02, 0.02), 0])
        lip[2] = TABLE_Z + vh + rng.uniform(0.05, 0.09) + self.cup_h * 0.5
        self.cup_start, self.cup_pour = cup_start, lip + np.array([self.cup_r + 0.02, 0, 0])
        self.lift = rng.uniform(0.02, 0.06)
        self.path_wobble = wobble(rng, 0.01)
        self.grip = rng.uniform(0.4, 0.7)
        self.props.update(vessel=vessel, pieces=n)
        add_distractors(b, rng, self.keep_out + [(cup_start[0], cup_start[1], 0.08)])

    def _tilt(self, u: float) -> float:
        return self.tilt_end * phase(self.warp(u), 0.30, 0.72)

    def _cup_pose(self, u: float) -> tuple[np.ndarray, np.ndarray]:
        w = self.warp(u)
        m = phase(w, 0.0, 0.42)
        pos = (1 - m) * self.cup_start + m * self.cup_pour + np.array([0, 0, self.lift * np.sin(np.pi * m)])
        pos = pos + self.path_wobble(u)
        # tilt about the hand's forearm axis: the cup's mouth turns towards the vessel (-x)
        R_hand = rot_axis(self.R0[:, 0], -self._tilt(u)) @ self.R0
        T_hand = make_T(R_hand, np.zeros(3))
        T_cup = T_hand @ self.T_hand_cup
        # translate so that the cup's centre follows the path
        centre_local = np.array([0, 0, self.cup_h / 2, 1.0])
        c_now = (T_cup @ centre_local)[:3]
        T_hand[:3, 3] = pos - c_now
        return T_hand, T_hand @ self.T_hand_cup

    def state(self, u: float) -> FrameState:
        T_hand, T_cup = self._cup_pose(u)
        tilt = self._tilt(u)
        poses = [(self.cup, T_cup)]
        fall = 0.12  # fraction of the clip a piece takes to fall
        landed = 0
        for i, body in enumerate(self.pieces):
            u_rel = self._release_u(i)
            if u_rel is None or u < u_rel:
                p = T_cup[:3, :3] @ self.piece_in_cup[i] + T_cup[:3, 3]
                R = T_cup[:3, :3] @ self.piece_rot[i]
            else:
                _, T_rel = self._cup_pose(u_rel)
                p0 = T_rel[:3, :3] @ self.piece_in_cup[i] + T_rel[:3, 3]
                tau = min(1.0, (u - u_rel) / fall)
                p = p0 + (self.piece_land[i] - p0) * tau
                p[2] = p0[2] + (self.piece_land[i][2] - p0[2]) * tau * tau  # accelerating fall
                R = rot_axis([1, 0.3, 0], 4.0 * tau) @ T_rel[:3, :3] @ self.piece_rot[i]
                landed += tau >= 1.0
            poses.append((body, make_T(R, p)))
        angles = grip(u, {"power": self.grip, "open": 1 - self.grip}, flutter=self.flutter)
        progress = {"cup_tilt_deg": float(np.rad2deg(tilt)), "pieces_in_vessel": float(landed), "pieces": float(len(self.pieces))}
        return FrameState(T_hand, angles, poses, progress)

    def _release_u(self, i: int) -> float | None:
        """The clip phase at which piece i leaves the cup (None if it never does)."""
        if not hasattr(self, "_tilt_table"):
            us = np.linspace(0, 1, 401)
            self._tilt_table = (us, np.array([self._tilt(x) for x in us]))
        us, tilts = self._tilt_table
        hit = np.nonzero(tilts >= self.release_tilt[i])[0]
        return float(us[hit[0]]) if len(hit) else None


# --- cut: a knife comes down through a vegetable or loaf on a board ---------------------------

FOOD = (
    ("cucumber", "cylinder", (0.25, 0.50, 0.18)),
    ("carrot", "cylinder", (0.90, 0.45, 0.12)),
    ("zucchini", "cylinder", (0.35, 0.55, 0.20)),
    ("bread", "box", (0.80, 0.58, 0.32)),
    ("cheese", "box", (0.95, 0.82, 0.40)),
    ("tofu", "box", (0.95, 0.94, 0.88)),
)


class Cut(Action):
    """Saw a knife down through a food item until its edge meets the board."""

    name = "cut"

    def build(self, b: Builder) -> None:
        rng, s = self.rng, self.shape.scale
        board_c = np.array([rng.uniform(-0.06, 0.06), rng.uniform(0.08, 0.16), TABLE_Z])
        bw, bd, bt = rng.uniform(0.16, 0.22), rng.uniform(0.12, 0.16), rng.uniform(0.012, 0.02)
        b.body([("box", jitter(rng, WOODS[:3]), (bw, bd, bt / 2), (0, 0, bt / 2))], make_T(t=board_c))
        self.board_c, self.board_half = board_c, np.array([bw, bd, bt / 2])
        top = TABLE_Z + bt
        name, kind, colour = FOOD[rng.integers(len(FOOD))]
        colour = jitter(rng, np.array([colour]), 0.05)
        length = rng.uniform(0.12, 0.18)
        if kind == "cylinder":
            r = rng.uniform(0.018, 0.03)
            half_h = r
        else:
            r = rng.uniform(0.025, 0.045)  # half depth
            half_h = rng.uniform(0.02, 0.04)
        self.food_h = 2 * half_h
        x0 = board_c[0] - rng.uniform(0.02, 0.06)
        x_left, x_right = x0 - length / 2, x0 + length / 2
        slice_w = rng.uniform(0.015, 0.03)
        self.x_cut = x_right - slice_w
        fy = board_c[1] + rng.uniform(-0.02, 0.02)
        self.food_x, self.food_y, self.food_half_depth = (x_left, x_right), fy, r

        def piece(a: float, c: float):
            L = c - a
            if kind == "cylinder":
                return [("cylinder", colour, (r, L), (0, 0, 0), rot_axis([0, 1, 0], np.pi / 2))], L
            return [("box", colour, (L / 2, r, half_h))], L

        parts_a, la = piece(x_left, self.x_cut - 0.0005)
        parts_b, lb = piece(self.x_cut + 0.0005, x_right)
        self.food_a = b.body(parts_a, make_T(t=[x_left + la / 2, fy, top + half_h]))
        self.food_b = b.body(parts_b)
        self.prop_names[self.food_b] = "slice"
        self.slice_T0 = make_T(t=[x_right - lb / 2, fy, top + half_h])
        self.slice_pivot = np.array([x_right, fy, top])
        self.food_top, self.board_top = top + 2 * half_h, top
        self.target_point = np.array([self.x_cut, fy, top])  # where the cut ends, on the board
        self.keep_out.append((board_c[0], board_c[1], 0.2))
        # knife: frame at the handle's centre, x along the blade, z the spine
        blade_l, blade_h = rng.uniform(0.11, 0.15), rng.uniform(0.025, 0.035)
        self.blade_start = 0.055
        steel, handle = (0.78, 0.79, 0.82), jitter(rng, np.array([[0.12, 0.1, 0.1], [0.45, 0.28, 0.15], [0.1, 0.2, 0.5]]))
        self.knife = b.body(
            [
                ("box", handle, (0.05, 0.0085, 0.011)),
                ("box", steel, (blade_l / 2, 0.001, blade_h / 2), (self.blade_start + blade_l / 2, 0, 0.006 - blade_h / 2)),
                ("box", steel, (0.006, 0.003, 0.009), (0.052, 0, 0.0)),
            ]
        )
        self.prop_names[self.knife] = "knife"
        self.edge_below_origin = blade_h - 0.006
        self.blade = (self.blade_start, self.blade_start + blade_l, blade_h)
        # the handle runs diagonally across the palm, blade out past the index knuckle
        # the knife's spine leans towards the back of the hand, so the knuckles face up
        d_h = np.array([0.64, 0.77, 0.0])
        d_h /= np.linalg.norm(d_h)
        lean = rng.uniform(np.deg2rad(25), np.deg2rad(45))
        z_h = np.array([-d_h[1], d_h[0], 0.0]) * np.cos(lean) + np.array([0.0, 0.0, 1.0]) * np.sin(lean)
        R_hand_knife = np.stack([d_h, np.cross(z_h, d_h), z_h], axis=1)
        self.T_hand_knife = make_T(R_hand_knife, np.array([0.058 * s, 0.005 * s, -0.026 * s]))
        # knife in the world: blade forward (+y) with a little downward pitch, in the cut plane
        pitch = rng.uniform(0.0, 0.15)
        fwd = np.array([0.0, np.cos(pitch), -np.sin(pitch)])
        self.R_knife = frame_from_xz(fwd, UP)
        # blade's middle over the food
        mid = self.blade_start + blade_l * rng.uniform(0.4, 0.6)
        self.knife_xy = np.array([self.x_cut, fy - mid * np.cos(pitch)])
        self.strokes, self.saw = int(rng.integers(1, 4)), rng.uniform(0.01, 0.025)
        self.start_gap = rng.uniform(0.005, 0.02)
        self.grip = rng.uniform(0.7, 1.0)
        self.props.update(food=name, slice_m=slice_w)
        add_distractors(b, rng, self.keep_out)

    def state(self, u: float) -> FrameState:
        w = self.warp(u)
        down = phase(w, 0.05, 0.85)
        edge_z = (self.food_top + self.start_gap) * (1 - down) + (self.board_top + 0.0005) * down
        saw = self.saw * np.sin(np.pi * self.strokes * phase(w, 0.05, 0.85)) * (1 - 0.5 * down)
        origin = np.array([self.knife_xy[0], self.knife_xy[1] + saw, edge_z + self.edge_below_origin])
        T_knife = make_T(self.R_knife, origin)
        T_hand = T_knife @ np.linalg.inv(self.T_hand_knife)
        # once through, the slice falls away from the blade
        fallen = phase(w, 0.82, 1.0)
        R_slice = rot_axis([0, 1, 0], 0.35 * fallen)
        T_slice = make_T(t=self.slice_pivot) @ make_T(R_slice) @ make_T(t=-self.slice_pivot) @ self.slice_T0
        T_slice[0, 3] += 0.006 * fallen
        angles = grip(u, {"power": self.grip, "hook": 1 - self.grip}, flutter=self.flutter)
        progress = {"knife_edge_above_board_m": float(edge_z - self.board_top), "food_height_m": self.food_h}
        return FrameState(T_hand, angles, [(self.knife, T_knife), (self.food_b, T_slice)], progress)


# --- place: carry an object onto a target spot ------------------------------------------------


class Place(Action):
    """Carry a grasped object along an arc and set it down on a target spot."""

    name = "place"

    def build(self, b: Builder) -> None:
        rng, s = self.rng, self.shape.scale
        kind = ("can", "box", "mug")[rng.integers(3)]
        colour = jitter(rng, VESSEL_COLOURS)
        if kind == "can":
            r, h = rng.uniform(0.028, 0.034), rng.uniform(0.09, 0.12)
            self.obj = b.body([("cylinder", colour, (r, h), (0, 0, h / 2)), ("cylinder", (0.8, 0.8, 0.82), (r * 0.98, 0.004), (0, 0, h))])
            half_w = r
        elif kind == "box":
            hx, hy, h = rng.uniform(0.025, 0.035), rng.uniform(0.03, 0.045), rng.uniform(0.08, 0.12)
            self.obj = b.body([("box", colour, (hx, hy, h / 2), (0, 0, h / 2))])
            half_w = hx
        else:
            h = 0.106
            self.obj = b.urdf("objects/mug.urdf", make_T(t=[0, 0, -50.0]), rgba=colour)
            half_w = 0.044
            h += 0.0
        self.obj_h = h
        self.prop_names[self.obj] = "object"
        tgt = np.array([rng.uniform(-0.15, -0.02), rng.uniform(0.12, 0.25), TABLE_Z])
        disc_r = rng.uniform(0.05, 0.075)
        b.body([("cylinder", jitter(rng, np.array([[0.9, 0.2, 0.2], [0.2, 0.6, 0.3], [0.95, 0.95, 0.95], [0.2, 0.3, 0.8]])), (disc_r, 0.004), (0, 0, 0.002))], make_T(t=tgt))
        self.target_point = tgt + np.array([0, 0, 0.004])
        start = np.array([rng.uniform(0.08, 0.16), rng.uniform(-0.02, 0.08), TABLE_Z + rng.uniform(0.02, 0.06)])
        self.start, self.end = start, self.target_point.copy()
        self.height = rng.uniform(0.06, 0.12)
        # top grasp: back of the hand up, fingers forward-down over the object
        pitch = rng.uniform(np.deg2rad(5), np.deg2rad(25))  # palm nearly level, fingers curled down
        yaw = rng.uniform(-0.3, 0.3)
        fwd = rot_z(yaw) @ np.array([0.0, 1.0, 0.0])
        x = fwd * np.cos(pitch) - UP * np.sin(pitch)
        z = fwd * np.sin(pitch) + UP * np.cos(pitch)
        self.R0 = np.stack([x, np.cross(z, x), z], axis=1)
        self.yaw_turn = rng.uniform(-0.4, 0.4)
        # the object's top touches the palm, the fingers close around its upper part:
        # the object's origin (base centre) in the hand frame
        grasp_world = self.R0 @ np.array([0.06 * s, 0.0, -0.013 * s]) - np.array([0, 0, h + 0.002])
        self.p_hand_obj = self.R0.T @ grasp_world
        self.obj_yaw0 = rng.uniform(0, 2 * np.pi)
        self.path_wobble = wobble(rng, 0.012)
        self.grip = rng.uniform(0.3, 0.6)
        self.props.update(object=kind, target_radius_m=disc_r)
        self.kind, self.disc_r, self.disc_c = kind, disc_r, tgt
        self.keep_out += [(tgt[0], tgt[1], disc_r + 0.03), (start[0], start[1], 0.08)]
        self.half_w = half_w
        add_distractors(b, rng, self.keep_out)

    def state(self, u: float) -> FrameState:
        w = self.warp(u)
        m = phase(w, 0.0, 1.0)
        P0, P3 = self.start, self.end
        P1, P2 = P0 + UP * self.height, P3 + UP * self.height
        base = (1 - m) ** 3 * P0 + 3 * (1 - m) ** 2 * m * P1 + 3 * (1 - m) * m**2 * P2 + m**3 * P3
        base = base + self.path_wobble(u)
        R_turn = rot_z(self.yaw_turn * m)
        R_hand = R_turn @ self.R0
        T_obj = make_T(R_turn @ rot_z(self.obj_yaw0), base)
        T_hand = make_T(R_hand, base - R_hand @ self.p_hand_obj)
        angles = grip(u, {"pinch": self.grip, "power": 1 - self.grip}, flutter=self.flutter)
        dist = float(np.linalg.norm(base - self.target_point))
        return FrameState(T_hand, angles, [(self.obj, T_obj)], {"object_to_target_m": dist})


ACTIONS: dict[str, type[Action]] = {a.name: a for a in (Open, Close, Pour, Cut, Place)}
"""The scripted actions by name."""
