"""Small rotation helpers shared by IK, rendering and retargeting (numpy, float64)."""

from __future__ import annotations

import numpy as np


def rot_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (N, 3) of rotations (N, 3, 3), robust near 0 and pi."""
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(cos)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    s = np.sin(ang)
    small = s < 1e-6
    out = np.where(small[:, None], 0.5 * v, v * (ang / np.where(small, 1.0, 2 * s))[:, None])
    near_pi = small & (ang > 3.0)
    for i in np.flatnonzero(near_pi):
        w, V = np.linalg.eigh((R[i] + R[i].T) / 2)
        out[i] = V[:, np.argmax(w)] * ang[i]
    return out


def quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (3, 3), PyBullet's order."""
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)
