"""Tabletop scenes shared by the synthetic source and the simulated robot tasks: table, room,
lights, props and pose helpers.

Everything is built for a right-handed actor; a left-handed clip is the mirror image in the
world x = 0 plane (`mirror_pose`). Props that are not mirror-symmetric (a door's hinge side, a
pan's handle) are built with their part offsets mirrored (`side_sign` -1), so that a mirrored
pose of a mirrored prop is exactly the mirror of the right-handed scene.

World frame: z up, the table top at `TABLE_Z`, the actor stands at -y looking towards +y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet_data

from embodiswap.robots._pybullet import load_urdf
from embodiswap.robots.camera import PinholeCamera, look_at
from embodiswap.robots.geometry import make_T, quat_from_matrix, rot_axis, rot_z
from embodiswap.robots.hand_body import loft_mesh

TABLE_Z = 0.625
"""Height of the table top (pybullet_data's table.urdf), metres."""

HIDDEN = (0.0, 0.0, -100.0)
"""Where a body goes to leave every camera's view."""

# World mirror x -> -x (left-handed clips), and the hand's own mirror y -> -y.
M_WORLD = np.diag([-1.0, 1.0, 1.0])
M_HAND = np.diag([1.0, -1.0, 1.0])


def mirror_pose(T: np.ndarray, local_mirror: np.ndarray = M_WORLD) -> np.ndarray:
    """The pose of the mirrored body: M_world T M_local (a proper rotation again)."""
    out = np.array(T, dtype=np.float64, copy=True)
    out[:3, :3] = M_WORLD @ out[:3, :3] @ local_mirror
    out[:3, 3] = M_WORLD @ out[:3, 3]
    return out


def smoothstep(u: np.ndarray | float) -> np.ndarray | float:
    """0 -> 1 with zero slope at both ends (quintic), u clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (u * (6 * u - 15) + 10)


def phase(u: float, start: float, end: float) -> float:
    """Smooth progress 0 -> 1 of a sub-motion that runs from `start` to `end` of the clip."""
    return float(smoothstep((u - start) / max(end - start, 1e-9)))


EPIC_K = np.array([[1050.0, 0.0, 960.0], [0.0, 1050.0, 540.0], [0.0, 0.0, 1.0]])
"""EPIC-KITCHENS-like intrinsics at 1920x1080 (pixels)."""


def egocentric_camera(width: int, height: int) -> PinholeCamera:
    """EPIC-like intrinsics (fx 1050 px at 1920x1080) centre-cropped to W:H, then scaled.

    Cropping first keeps the pixels square when the aspect is not 16:9.
    """
    K = EPIC_K.copy()
    cw, ch = 1920.0, 1080.0
    aspect = width / height
    if aspect < cw / ch:
        new_w = ch * aspect
        K[0, 2] -= (cw - new_w) / 2
        cw = new_w
    else:
        new_h = cw / aspect
        K[1, 2] -= (ch - new_h) / 2
        ch = new_h
    return PinholeCamera(K, int(round(cw)), int(round(ch))).scaled(width, height)


class HeadMotion:
    """The head above and behind the hand, looking ahead of it, swaying a little."""

    def __init__(self, rng: np.random.Generator, focus: np.ndarray) -> None:
        # at arm's length from the middle of the hand's path, looking down 50-70 degrees
        dist, elev = rng.uniform(0.42, 0.52), np.deg2rad(rng.uniform(50, 70))
        side = rng.uniform(-0.35, -0.12)  # the head is left of the right hand
        self.eye0 = np.asarray(focus, dtype=np.float64) + dist * np.array([side, -np.cos(elev), np.sin(elev)])
        self.look_ahead = np.array([rng.uniform(-0.03, 0.0), rng.uniform(0.02, 0.08), rng.uniform(-0.06, -0.02)])
        self.follow = rng.uniform(0.4, 0.6)
        self.focus0 = np.asarray(focus, dtype=np.float64)
        self.freq = rng.uniform(0.2, 0.8, 6)
        self.ph = rng.uniform(0, 2 * np.pi, 6)
        self.amp = np.concatenate([rng.uniform(0.004, 0.015, 3), rng.uniform(0.003, 0.012, 3)])
        self.roll0, self.roll_amp = rng.uniform(-0.06, 0.06), rng.uniform(0.005, 0.03)

    def pose(self, t_s: float, hand_pos: np.ndarray) -> np.ndarray:
        """T_world_camera at time t_s (seconds) with the hand at hand_pos (right-handed layout)."""
        sway = self.amp * np.sin(2 * np.pi * self.freq * t_s + self.ph)
        eye = self.eye0 + sway[:3]
        target = self.focus0 + self.follow * (hand_pos - self.focus0) + self.look_ahead + sway[3:]
        T = look_at(eye, target)
        roll = self.roll0 + self.roll_amp * np.sin(2 * np.pi * self.freq[0] * t_s + self.ph[3])
        T[:3, :3] = T[:3, :3] @ rot_axis([0, 0, 1], roll)
        return T



class Builder:
    """Creates visual-only PyBullet bodies in one client; remembers every body it made."""

    def __init__(self, client: int, side_sign: float = 1.0) -> None:
        import pybullet as pb

        self.pb, self.client, self.side_sign = pb, client, side_sign
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)

    def _visual(self, kind: str, rgba, size, offset=(0, 0, 0), R=None) -> int:
        pb, c = self.pb, self.client
        pos = (M_WORLD @ np.asarray(offset, float)) if self.side_sign < 0 else np.asarray(offset, float)
        R = np.eye(3) if R is None else np.asarray(R, float)
        if self.side_sign < 0:
            R = M_WORLD @ R @ M_WORLD
        kw = dict(
            rgbaColor=[*rgba[:3], 1.0],
            specularColor=[0.15, 0.15, 0.15],
            visualFramePosition=pos.tolist(),
            visualFrameOrientation=quat_from_matrix(R),
            physicsClientId=c,
        )
        if kind == "box":
            return pb.createVisualShape(pb.GEOM_BOX, halfExtents=list(size), **kw)
        if kind == "cylinder":
            return pb.createVisualShape(pb.GEOM_CYLINDER, radius=size[0], length=size[1], **kw)
        if kind == "sphere":
            return pb.createVisualShape(pb.GEOM_SPHERE, radius=size[0], **kw)
        if kind == "mesh":
            v, idx, n = size
            if self.side_sign < 0:
                v, n = v * np.diag(M_WORLD), n * np.diag(M_WORLD)
                idx = idx.reshape(-1, 3)[:, ::-1].reshape(-1)
            return pb.createVisualShape(
                pb.GEOM_MESH, vertices=v.tolist(), indices=[int(i) for i in idx], normals=n.tolist(), **kw
            )
        raise ValueError(f"unknown primitive {kind!r}")

    def body(self, parts: list[tuple], T: np.ndarray | None = None) -> int:
        """One body from parts (kind, rgba, size[, offset[, R]]) in its frame; returns its id.

        Part offsets are in the right-handed layout and are mirrored for a left-handed scene.
        """
        pb, c = self.pb, self.client
        shapes = [self._visual(*p) for p in parts]
        n = len(shapes) - 1
        body = pb.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=shapes[0],
            basePosition=HIDDEN,
            linkMasses=[0] * n,
            linkCollisionShapeIndices=[-1] * n,
            linkVisualShapeIndices=shapes[1:],
            linkPositions=[[0, 0, 0]] * n,
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=[0] * n,
            linkJointTypes=[pb.JOINT_FIXED] * n,
            linkJointAxis=[[0, 0, 1]] * n,
            physicsClientId=c,
        )
        if T is not None:
            self.place(body, T)
        return body

    def urdf(self, name: str, T: np.ndarray, scale: float = 1.0, rgba=None) -> int:
        """A pybullet_data URDF placed at T (right-handed layout)."""
        body = load_urdf(self.pb, self.client, name, globalScaling=scale, useFixedBase=True)
        if rgba is not None:
            for shape in self.pb.getVisualShapeData(body, physicsClientId=self.client):
                self.pb.changeVisualShape(body, shape[1], rgbaColor=[*rgba[:3], 1.0], physicsClientId=self.client)
        self.place(body, T)
        return body

    def place(self, body: int, T: np.ndarray) -> None:
        """Move a body to pose T given in the right-handed layout (mirrored for a left scene)."""
        T = np.asarray(T, dtype=np.float64)
        if self.side_sign < 0:
            T = mirror_pose(T)
        self.pb.resetBasePositionAndOrientation(
            body, T[:3, 3].tolist(), quat_from_matrix(T[:3, :3]), physicsClientId=self.client
        )


def revolve_mesh(profile: np.ndarray, n_segments: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A surface of revolution about local z from rows (height, radius, normal sign).

    Going up the outside (sign +1) and back down the inside (sign -1) makes a cup or a bowl
    with a wall thickness; the last ring is closed by the inner floor.
    """
    profile = np.asarray(profile, dtype=np.float64)
    centres = np.stack([profile[:, 0], np.zeros(len(profile)), np.zeros(len(profile))], axis=1)
    v, idx, n = loft_mesh(centres, profile[:, 1], profile[:, 1], n_segments, normal_sign=profile[:, 2])
    # loft runs along x; a cyclic permutation (x, y, z) -> (y, z, x) makes that axis z
    perm = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=np.float64)
    return v @ perm.T, idx, n @ perm.T


def cup_mesh(radius: float, height: float, wall: float = 0.004):
    """An open cup, base at z = 0."""
    r0 = 0.85 * radius
    prof = [
        (0.0, r0 - 0.004, 1),
        (0.003, r0, 1),
        (height, radius, 1),
        (height + 0.002, radius - wall / 2, 1),
        (height, radius - wall, -1),
        (0.008, r0 - wall, -1),
    ]
    return revolve_mesh(np.array(prof))


def bowl_mesh(radius: float, height: float, wall: float = 0.005):
    """An open bowl, base at z = 0; returns the mesh."""
    prof = [
        (0.0, 0.45 * radius, 1),
        (0.25 * height, 0.72 * radius, 1),
        (0.65 * height, 0.93 * radius, 1),
        (height, radius, 1),
        (height + 0.002, radius - wall / 2, 1),
        (height, radius - wall, -1),
        (0.6 * height, 0.9 * radius - wall, -1),
        (0.2 * height + wall, 0.62 * radius - wall, -1),
        (wall + 0.002, 0.4 * radius, -1),
    ]
    return revolve_mesh(np.array(prof))


@dataclass(frozen=True)
class Lighting:
    """The light of one clip.

    Attributes:
        direction: (3,) towards the light, world frame.
        color: light RGB, 0..1.
        ambient, diffuse, specular: TinyRenderer's lighting coefficients.
    """

    direction: tuple[float, float, float]
    color: tuple[float, float, float]
    ambient: float
    diffuse: float
    specular: float

    def render_kwargs(self) -> dict:
        """Keyword arguments for `embodiswap.robots.camera.render`."""
        return dict(
            light_direction=self.direction,
            light_color=self.color,
            light_ambient=self.ambient,
            light_diffuse=self.diffuse,
            light_specular=self.specular,
        )

    def mirrored(self) -> "Lighting":
        """The same light in the mirrored (left-handed) scene."""
        d = self.direction
        return Lighting((-d[0], d[1], d[2]), self.color, self.ambient, self.diffuse, self.specular)


def sample_lighting(rng: np.random.Generator) -> Lighting:
    """Overhead light from a random direction, warm to cool white, varied contrast."""
    az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.deg2rad(35), np.deg2rad(80))
    direction = (np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el))
    warmth = rng.uniform(-1, 1)
    color = np.clip(np.array([1.0, 0.97, 0.92]) + warmth * np.array([0.0, -0.03, -0.10]), 0, 1)
    return Lighting(
        tuple(float(v) for v in direction),
        tuple(float(v) for v in color),
        float(rng.uniform(0.5, 0.7)),
        float(rng.uniform(0.3, 0.55)),
        float(rng.uniform(0.02, 0.12)),
    )


TABLE_COLOURS = np.array(
    [
        [0.76, 0.60, 0.42],  # oak
        [0.55, 0.38, 0.24],  # walnut
        [0.92, 0.92, 0.90],  # white laminate
        [0.55, 0.56, 0.58],  # steel grey
        [0.30, 0.30, 0.32],  # dark stone
        [0.85, 0.78, 0.65],  # beech
    ]
)
WALL_COLOURS = np.array([[0.90, 0.88, 0.82], [0.75, 0.82, 0.85], [0.85, 0.80, 0.70], [0.60, 0.62, 0.60]])
FLOOR_COLOURS = np.array([[0.45, 0.40, 0.35], [0.70, 0.70, 0.68], [0.35, 0.30, 0.28]])


def jitter(rng: np.random.Generator, palette: np.ndarray, amount: float = 0.06) -> tuple[float, float, float]:
    """A palette colour with a little random variation."""
    c = palette[rng.integers(len(palette))] * rng.uniform(1 - amount, 1 + amount, 3)
    return tuple(float(v) for v in np.clip(c, 0, 1))


def build_room(b: Builder, rng: np.random.Generator) -> dict:
    """A table top wide and deep enough to fill the view below the horizon, and a back wall.

    TinyRenderer shades every covered pixel of every surface, textured ones at about twice
    the cost, so the room is two flat-coloured slabs and nothing hidden behind them (no floor
    under the table, no legs); see the synthetic benchmark.

    Returns:
        a description of what was drawn (JSON values) for the clip's attributes.
    """
    colour = jitter(rng, TABLE_COLOURS)
    b.body([("box", colour, (1.6, 0.8, 0.02))], make_T(t=[0.0, 0.3, TABLE_Z - 0.02]))
    wall_y = float(rng.uniform(0.75, 1.0))
    wall = jitter(rng, WALL_COLOURS)
    b.body([("box", wall, (2.5, 0.01, 0.8))], make_T(t=[0, wall_y + 0.01, TABLE_Z + 0.8]))
    mat = None
    if rng.random() < 0.5:  # a cloth or mat under the work area
        mat = jitter(rng, np.array([[0.8, 0.3, 0.3], [0.3, 0.5, 0.7], [0.9, 0.9, 0.85], [0.4, 0.6, 0.4]]))
        b.body([("box", mat, (rng.uniform(0.2, 0.3), rng.uniform(0.15, 0.22), 0.0015))],
               make_T(rot_z(rng.uniform(-0.2, 0.2)), [rng.uniform(-0.1, 0.1), rng.uniform(0.05, 0.2), TABLE_Z + 0.0015]))
    return {"table_rgb": colour, "wall_rgb": wall, "wall_y": wall_y, "mat_rgb": mat}


DISTRACTORS = (
    ("objects/mug.urdf", 1.0),
    ("lego/lego.urdf", 1.6),
    ("jenga/jenga.urdf", 0.9),
    ("duck_vhacd.urdf", 0.7),
    ("cube_small.urdf", 1.2),
)


def add_distractors(b: Builder, rng: np.random.Generator, keep_out: list[tuple[float, float, float]]) -> list[str]:
    """1-3 pybullet_data objects on the table, away from the discs (x, y, radius) in keep_out."""
    names = []
    for _ in range(int(rng.integers(1, 4))):
        for _attempt in range(20):
            x, y = rng.uniform(-0.45, 0.45), rng.uniform(-0.05, 0.5)
            if all((x - kx) ** 2 + (y - ky) ** 2 > (kr + 0.06) ** 2 for kx, ky, kr in keep_out):
                break
        else:
            continue
        name, scale = DISTRACTORS[rng.integers(len(DISTRACTORS))]
        T = make_T(rot_z(rng.uniform(0, 2 * np.pi)), [x, y, TABLE_Z + 0.001])
        if name.startswith("duck"):
            T[:3, :3] = T[:3, :3] @ rot_axis([1, 0, 0], np.pi / 2)
        body = b.urdf(name, T, scale=scale)
        aabb_min, _ = b.pb.getAABB(body, physicsClientId=b.client)
        T[2, 3] += TABLE_Z - aabb_min[2]  # rest it on the table whatever the mesh origin
        b.place(body, T)
        keep_out.append((x, y, 0.06))
        names.append(name)
    return names
