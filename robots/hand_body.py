"""The PyBullet body of the procedural hand of `embodiswap.robots.hand`.

The hand is a set of visual-only bodies driven by the numpy forward kinematics, so what is
drawn is exactly where the keypoints are: one tapered capsule per phalanx whose end
spheres are centred on the keypoints, a lofted palm mesh rigid in the hand frame, and a lofted forearm and
sleeve from the wrist back towards the elbow (out of the bottom of an egocentric image).
"""

from __future__ import annotations

import numpy as np

from embodiswap.robots.geometry import FINGER_BONES, quat_from_matrix
from embodiswap.robots.hand import (
    THENAR_HALF_THICKNESS,
    TIP_TAPER,
    WRIST_HALF_THICKNESS,
    HandShape,
    hand_chain,
)

# Where hidden bodies go: far below the floor, outside any camera's far plane.
_HIDDEN = (0.0, 0.0, -100.0)


def loft_mesh(
    centres: np.ndarray,
    semi_u: np.ndarray,
    semi_v: np.ndarray,
    n_segments: int = 16,
    exponent: float = 2.0,
    normal_sign: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed tube through rings perpendicular to local x, capped at both ends.

    Ring i is a superellipse centred at centres[i] in the local y (semi-axis semi_u[i]) and
    z (semi_v[i]) directions; exponent 2 is an ellipse, larger is boxier. A ring with
    normal_sign -1 faces inwards: the inner wall of a cup or bowl lofted back down.

    Returns:
        vertices (V, 3), triangle indices (F*3,) int, vertex normals (V, 3).
    """
    centres = np.asarray(centres, dtype=np.float64)
    phi = np.linspace(0.0, 2 * np.pi, n_segments, endpoint=False)
    c, s = np.cos(phi), np.sin(phi)
    p = 2.0 / exponent
    cu, sv = np.sign(c) * np.abs(c) ** p, np.sign(s) * np.abs(s) ** p
    signs = np.ones(len(centres)) if normal_sign is None else np.asarray(normal_sign, dtype=np.float64)
    rings, normals = [], []
    for ctr, a, b, sign in zip(centres, semi_u, semi_v, signs):
        rings.append(ctr + np.stack([np.zeros_like(c), a * cu, b * sv], axis=1))
        n = np.stack([np.zeros_like(c), c / a, s / b], axis=1)
        normals.append(sign * n / np.linalg.norm(n, axis=1, keepdims=True))
    R, N = len(rings), n_segments
    verts = np.concatenate(rings + [centres[:1], centres[-1:]])
    axis_dir = centres[-1] - centres[0]
    axis_dir /= np.linalg.norm(axis_dir)
    norms = np.concatenate(normals + [-axis_dir[None], axis_dir[None]])
    tris = []
    for r in range(R - 1):
        for j in range(N):
            a, b = r * N + j, r * N + (j + 1) % N
            c_, d = a + N, b + N
            tris += [(a, b, d), (a, d, c_)]
    first, last = R * N, R * N + 1
    for j in range(N):
        tris.append((first, (j + 1) % N, j))
        tris.append((last, (R - 1) * N + j, (R - 1) * N + (j + 1) % N))
    tris = np.asarray(tris, dtype=np.int64)
    # Orient every triangle outwards (the winding depends on the direction of the loft).
    v0, v1, v2 = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    face_n = np.cross(v1 - v0, v2 - v0)
    outward = (face_n * norms[tris].mean(axis=1)).sum(axis=1) >= 0
    tris[~outward] = tris[~outward][:, ::-1]
    return verts, tris.reshape(-1), norms


def bone_mesh(length: float, r0: float, r1: float, n_segments: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A tapered capsule along local x from 0 to `length`, end spheres r0 and r1 (metres).

    The end spheres are centred on the two joints, so a keypoint is one radius beneath the skin.
    """
    th = np.linspace(-np.pi / 2, 0.0, 4)[1:]
    x0, rad0 = r0 * np.sin(th) * 0.999, r0 * np.cos(th)
    mid = np.linspace(0.0, length, 4)[1:-1]
    th1 = np.linspace(0.0, np.pi / 2, 4)[:-1]
    x1, rad1 = length + r1 * np.sin(th1), r1 * np.cos(th1)
    x = np.concatenate([[-r0 * 0.999], x0, mid, x1, [length + r1 * 0.999]])
    rad = np.concatenate([[0.3 * r0], rad0, r0 + (r1 - r0) * mid / length, rad1, [0.3 * r1]])
    centres = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    return loft_mesh(centres, rad, rad, n_segments)


def palm_mesh(shape: HandShape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Palm mesh in the hand frame (metres): flat, widening from the wrist to the knuckles."""
    s = shape.scale
    # x, centre y, centre z, half-width, half-thickness (scale 1, right hand)
    rings = np.array(
        [
            [0.000, 0.000, 0.000, 0.025, WRIST_HALF_THICKNESS],
            [0.020, 0.003, 0.000, 0.032, THENAR_HALF_THICKNESS],
            [0.045, 0.000, -0.001, 0.038, 0.0125],
            [0.068, -0.004, 0.000, 0.040, 0.0105],
            [0.083, -0.004, 0.000, 0.039, 0.0072],
            [0.089, -0.004, 0.000, 0.033, 0.0050],
        ]
    )
    centres = np.stack([rings[:, 0], rings[:, 1], rings[:, 2]], axis=1) * s
    verts, tris, norms = loft_mesh(centres, rings[:, 3] * s, rings[:, 4] * s, 18, exponent=2.6)
    # Shear the distal rings so the knuckle line slants from index (distal) to pinky.
    n = 18
    for r, k in ((3, 0.12), (4, 0.21), (5, 0.21)):
        sl = slice(r * n, (r + 1) * n)
        verts[sl, 0] += k * (verts[sl, 1] - centres[r, 1])
    verts[-1, 0] += 0.0
    return _mirrored(shape, verts, tris, norms)


def _forearm_semi_axes(x: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Half-width and half-thickness of the forearm at distance -x behind the wrist."""
    d = np.clip(-x, 0.0, None)
    xs = np.array([0.0, 0.03, 0.08, 0.15, 0.22, 0.50])
    a = np.interp(d, xs, [0.025, 0.027, 0.032, 0.036, 0.037, 0.040]) * s
    b = np.interp(d, xs, [WRIST_HALF_THICKNESS, 0.0145, 0.019, 0.023, 0.025, 0.028]) * s
    return a, b


def forearm_mesh(shape: HandShape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bare forearm from the wrist back under the sleeve, in the forearm frame (x distal)."""
    x = np.array([0.004, -0.015, -0.04, -0.08, -0.13, -0.19, -0.26])
    x = x[x > -(shape.cuff_m + 0.04)]
    x = np.append(x, -(shape.cuff_m + 0.04))
    a, b = _forearm_semi_axes(x, shape.scale)
    centres = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    return _mirrored(shape, *loft_mesh(centres, a, b, 16))


def sleeve_mesh(shape: HandShape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sleeve from the cuff to well past the elbow, in the forearm frame (x distal)."""
    x = -shape.cuff_m - np.array([0.0, 0.004, 0.03, 0.08, 0.15, 0.25, 0.40])
    a, b = _forearm_semi_axes(x, shape.scale)
    slack = np.array([0.0045, 0.008, 0.009, 0.011, 0.013, 0.016, 0.02])
    centres = np.stack([x, np.zeros_like(x), -0.3 * slack], axis=1)
    return _mirrored(shape, *loft_mesh(centres, a + slack, b + slack, 16, exponent=2.2))


def nail_mesh(length: float, half_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A thin, slightly domed fingernail along local x (0..length), its back facing +z."""
    x = np.linspace(0.0, length, 5)
    w = half_width * np.sqrt(np.clip(1 - ((x - 0.55 * length) / (0.6 * length)) ** 2, 0.15, 1.0))
    centres = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    return loft_mesh(centres, w, np.full_like(x, 0.0009), 10, exponent=2.0)


def _mirrored(shape: HandShape, verts: np.ndarray, tris: np.ndarray, norms: np.ndarray):
    if shape.mirror > 0:
        return verts, tris, norms
    m = np.array([1.0, -1.0, 1.0])
    # A mirror flips orientation: reverse each triangle so it still faces outwards.
    return verts * m, tris.reshape(-1, 3)[:, ::-1].reshape(-1), norms * m


def forearm_frame(T_world_hand: np.ndarray, elbow_world: np.ndarray) -> np.ndarray:
    """`T_world_forearm`: origin at the wrist, x from the elbow to the wrist, z dorsal-ish."""
    T = np.asarray(T_world_hand, dtype=np.float64)
    wrist = T[:3, 3]
    x = wrist - np.asarray(elbow_world, dtype=np.float64)
    x /= np.linalg.norm(x)
    z = T[:3, 2] - np.dot(T[:3, 2], x) * x
    z /= np.linalg.norm(z)
    out = np.eye(4)
    out[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    out[:3, 3] = wrist
    return out


class HandBody:
    """The hand, forearm and sleeve as visual-only PyBullet bodies in one client.

    Building it creates the shapes once; `set_pose` moves them every frame and returns the
    world keypoints it drew; `hide` moves them out of every camera's view (used to render the
    hand-free background with the same renderer and scene).
    """

    def __init__(self, client: int, shape: HandShape) -> None:
        import pybullet as pb

        self.client, self.shape = client, shape
        skin = [*shape.skin_rgb, 1.0]
        sleeve = [*shape.sleeve_rgb, 1.0]
        spec = [0.08, 0.08, 0.08]

        def mesh_body(mesh, rgba):
            v, idx, n = mesh
            vs = pb.createVisualShape(
                pb.GEOM_MESH,
                vertices=v.tolist(),
                indices=[int(i) for i in idx],
                normals=n.tolist(),
                rgbaColor=rgba,
                specularColor=spec,
                physicsClientId=client,
            )
            return pb.createMultiBody(0, -1, vs, _HIDDEN, physicsClientId=client)

        self.palm_id = mesh_body(palm_mesh(shape), skin)
        self.forearm_id = mesh_body(forearm_mesh(shape), skin)
        self.sleeve_id = mesh_body(sleeve_mesh(shape), sleeve)
        lengths, radii = shape.bone_lengths_m, shape.bone_radii_m
        self.bone_ids = []
        for f in range(5):
            for i in range(3):
                r_next = radii[f, i + 1] if i < 2 else TIP_TAPER * radii[f, i]
                self.bone_ids.append(mesh_body(bone_mesh(lengths[f, i], radii[f, i], r_next), skin))
        # fingernails: lighter and pinker than the skin, on the back of each distal bone
        nail_rgba = [*(0.55 * np.asarray(shape.skin_rgb) + 0.45 * np.array([0.95, 0.82, 0.80])), 1.0]
        self.nail_ids = []
        for f in range(5):
            L, r = lengths[f, 2], radii[f, 2]
            # bedded in the skin so it shows without standing proud of the fingertip
            v, idx, n = nail_mesh(0.55 * L, 0.7 * r)
            v = v + np.array([0.38 * L, 0.0, 0.9 * r * TIP_TAPER])
            self.nail_ids.append(mesh_body((v, idx, n), nail_rgba))  # symmetric: no mirroring needed
        self.body_ids: tuple[int, ...] = (self.palm_id, self.forearm_id, self.sleeve_id, *self.bone_ids, *self.nail_ids)

    def set_pose(self, angles: np.ndarray, T_world_hand: np.ndarray, elbow_world: np.ndarray) -> np.ndarray:
        """Place the hand; returns the (21, 3) world keypoints that were drawn, metres."""
        import pybullet as pb

        c = self.client
        T = np.asarray(T_world_hand, dtype=np.float64)
        kp_hand, frames = hand_chain(self.shape, angles)
        kp = kp_hand @ T[:3, :3].T + T[:3, 3]
        pb.resetBasePositionAndOrientation(self.palm_id, T[:3, 3].tolist(), quat_from_matrix(T[:3, :3]), physicsClientId=c)
        Tf = forearm_frame(T, elbow_world)
        q = quat_from_matrix(Tf[:3, :3])
        for body in (self.forearm_id, self.sleeve_id):
            pb.resetBasePositionAndOrientation(body, Tf[:3, 3].tolist(), q, physicsClientId=c)
        for body, (a, b), R in zip(self.bone_ids, FINGER_BONES, frames):
            pb.resetBasePositionAndOrientation(body, kp[a].tolist(), quat_from_matrix(T[:3, :3] @ R), physicsClientId=c)
        for f, body in enumerate(self.nail_ids):
            bone = 3 * f + 2
            a = FINGER_BONES[bone][0]
            pb.resetBasePositionAndOrientation(
                body, kp[a].tolist(), quat_from_matrix(T[:3, :3] @ frames[bone]), physicsClientId=c
            )
        return kp

    def hide(self) -> None:
        """Move every hand body out of view."""
        import pybullet as pb

        for body in self.body_ids:
            pb.resetBasePositionAndOrientation(body, _HIDDEN, (0, 0, 0, 1), physicsClientId=self.client)


__all__ = ["HandBody", "forearm_frame", "loft_mesh", "palm_mesh", "forearm_mesh", "sleeve_mesh"]
