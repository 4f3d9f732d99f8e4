"""Pose maths every layer uses, and the hand keypoint convention: the bottom of the house.

This module imports nothing else of embodiswap (import-linter holds it to that), so the
pipeline steps, the storage sources, the perception backends, the policy and the robot code
all share one copy of each formula.

Conventions:
- Rotations are (..., 3, 3) proper orthonormal matrices; angles are radians unless a name
  ends in `_deg`.
- Poses are (..., 4, 4) homogeneous rigid transforms in metres, named by their frames:
  `T_world_camera` maps camera-frame points into the world frame (the camera's pose in the
  world). Cameras are OpenCV cameras (x right, y down, z forward).
- Quaternions are (x, y, z, w), PyBullet's order, unit length and w >= 0.
- The 6D rotation (Zhou et al.) is the first column of a rotation then its second column.
- The 9-number relative-pose label (PAPER.md section 4) is [t (3), a1 (3), a2 (3)]: the
  translation of T_rel = T_current^-1 @ T_future (expressed in the current gripper frame)
  and the 6D of its rotation.

The 6D, geodesic, pose inversion and label functions take numpy arrays or torch tensors with
any leading batch shape and return the same kind. torch is never imported here: a tensor can
only exist once the caller has imported torch, so the check looks torch up in `sys.modules`.
"""

from __future__ import annotations

import sys

import numpy as np

# --------------------------------------------------------------------------- hand keypoints

# The 21 hand keypoints in the MANO / OpenPose order of PAPER.md section 2: 0 wrist; 1-4 thumb
# CMC, MCP, IP, tip; 5-8 index MCP, PIP, DIP, tip; 9-12 middle; 13-16 ring; 17-20 pinky.
NUM_KEYPOINTS = 21
KEYPOINT_NAMES = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)  # fmt: skip
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
# Keypoint index of each finger's first joint (the thumb's CMC, the fingers' MCP); the next
# three keypoints of the finger follow it, the tip last.
FINGER_BASE = (1, 5, 9, 13, 17)
WRIST, THUMB_CMC, INDEX_MCP, MIDDLE_MCP, RING_MCP, PINKY_MCP = 0, *FINGER_BASE
# (parent, child) keypoint pairs of the 15 phalanges (the thumb metacarpal counted as one).
FINGER_BONES: tuple[tuple[int, int], ...] = tuple((b + i, b + i + 1) for b in FINGER_BASE for i in range(3))
# The 20 edges of the hand skeleton for drawing: the wrist to each finger base, then the phalanges.
HAND_BONES: tuple[tuple[int, int], ...] = tuple((WRIST if j in FINGER_BASE else j - 1, j) for j in range(1, NUM_KEYPOINTS))


def palm_cross(keypoints_3d: np.ndarray) -> np.ndarray:
    """(..., 3) the palm's normal, not normalised: (index knuckle - wrist) x (little-finger knuckle
    - wrist), the paper's G_z. It points out of the palm of a right hand and out of the back of a
    left one (a reflection swaps them); its length is twice the triangle's area (0: degenerate)."""
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    return np.cross(kp[..., INDEX_MCP, :] - kp[..., WRIST, :], kp[..., PINKY_MCP, :] - kp[..., WRIST, :])


# --------------------------------------------------------------------------- numpy or torch


def _torch_tensor(x) -> bool:
    """Whether x is a torch tensor (without importing torch)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


# --------------------------------------------------------------------------- rotations


def skew(v) -> np.ndarray:
    """Cross-product matrix (3, 3) of a vector (3,): skew(v) @ u == cross(v, u)."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rot_axis(axis, angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) by `angle_rad` about `axis` (3,), any non-zero length (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    K = skew(a / np.linalg.norm(a))
    return np.eye(3) + np.sin(angle_rad) * K + (1 - np.cos(angle_rad)) * K @ K  # the order the callers had


def rot_x(angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) by `angle_rad` about x."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) by `angle_rad` about y."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) by `angle_rad` about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (..., 3) of rotations (..., 3, 3), robust near 0 and pi.

    The vector's direction is the axis and its length the angle in radians (0..pi).
    """
    R = np.asarray(R, dtype=np.float64)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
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
    return out.reshape(shape + (3,))


def slerp_rotation(R0: np.ndarray, R1: np.ndarray, t: float) -> np.ndarray:
    """Rotation (3, 3) a fraction `t` of the geodesic way from R0 to R1 (3, 3): R0 exp(t log(R0^T R1))."""
    w = rot_log(R0.T @ R1) * t
    angle = np.linalg.norm(w)
    if angle < 1e-12:
        return np.array(R0, dtype=np.float64, copy=True)
    return R0 @ rot_axis(w, angle)


def frame_from_xz(x, z_hint) -> np.ndarray:
    """Rotation (3, 3) whose x column is `x` (3,) and whose z column is as close to `z_hint` as possible.

    The columns are x, z cross x, z: a right-handed frame. `z_hint` must not be parallel to x.
    """
    x = np.asarray(x, dtype=np.float64)
    x = x / np.linalg.norm(x)
    z = np.asarray(z_hint, dtype=np.float64) - np.dot(z_hint, x) * x
    z = z / np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=1)


# --------------------------------------------------------------------------- quaternions


def quat_from_matrix(R) -> np.ndarray:
    """Unit quaternion (..., 4) as (x, y, z, w), w >= 0, of rotations (..., 3, 3).

    Shepperd's method: each quaternion is computed from the largest of its four components,
    so no square root of a number near zero sets a component's precision.
    """
    R = np.asarray(R, dtype=np.float64)
    shape = R.shape[:-2]
    q = np.array([_quat_one(r) for r in R.reshape(-1, 3, 3)]).reshape(shape + (4,))
    return q


def _quat_one(R: np.ndarray) -> np.ndarray:
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[3] = (R[k, j] - R[j, k]) / s
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = q / np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quat(q) -> np.ndarray:
    """Rotations (..., 3, 3) of quaternions (..., 4) in (x, y, z, w) order (normalised first)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


# --------------------------------------------------------------------------- 6D and angles

# 6D of the identity rotation: the label of "no motion" is zeros(3) + IDENTITY_6D.
IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


def _cat(parts):
    if _torch_tensor(parts[0]):
        return sys.modules["torch"].cat(parts, -1)
    return np.concatenate(parts, -1)


def matrix_to_6d(R):
    """Rotation (..., 3, 3) -> 6D (..., 6): its first column then its second column."""
    return _cat([R[..., :, 0], R[..., :, 1]])


def sixd_to_matrix(d6, eps: float = 1e-8):
    """6D (..., 6) -> rotation (..., 3, 3) by Gram-Schmidt.

    b1 = a1 / |a1|, b2 = normalise(a2 - (b1 . a2) b1), b3 = b1 x b2; the columns are b1, b2, b3.
    Any 6 numbers whose two halves are not parallel give a proper rotation.
    """
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    if _torch_tensor(d6):
        torch = sys.modules["torch"]
        b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(eps)
        b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
        b2 = b2 / b2.norm(dim=-1, keepdim=True).clamp_min(eps)
        b3 = torch.linalg.cross(b1, b2, dim=-1)
        return torch.stack([b1, b2, b3], dim=-1)
    b1 = a1 / np.maximum(np.linalg.norm(a1, axis=-1, keepdims=True), eps)
    b2 = a2 - (b1 * a2).sum(-1, keepdims=True) * b1
    b2 = b2 / np.maximum(np.linalg.norm(b2, axis=-1, keepdims=True), eps)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def geodesic_deg(R_a, R_b):
    """Angle of R_a^T R_b in degrees, (..., 3, 3) x2 -> (...,): arccos((trace - 1) / 2)."""
    if _torch_tensor(R_a):
        torch = sys.modules["torch"]
        tr = (R_a * R_b).sum(dim=(-1, -2))  # trace(R_a^T R_b)
        return torch.rad2deg(torch.arccos(((tr - 1) / 2).clamp(-1.0, 1.0)))
    tr = (R_a * R_b).sum(axis=(-1, -2))
    return np.degrees(np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0)))


# --------------------------------------------------------------------------- rigid transforms


def make_T(R=None, t=None) -> np.ndarray:
    """A (4, 4) rigid transform from a rotation (3, 3) and a translation (3,) (either left out: identity)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def invert_pose(T):
    """Inverse of rigid transforms (..., 4, 4) using R^T (no general matrix inverse)."""
    R, t = T[..., :3, :3], T[..., :3, 3:]
    if _torch_tensor(T):
        Rt = R.transpose(-1, -2)
        out = sys.modules["torch"].zeros_like(T)
    else:
        Rt = R.swapaxes(-1, -2)
        out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -(Rt @ t)
    out[..., 3, 3] = 1.0
    return out


# --------------------------------------------------------------------------- relative-pose labels


def pose_to_label(T):
    """(..., 4, 4) -> (..., 9): translation then 6D."""
    return _cat([T[..., :3, 3], matrix_to_6d(T[..., :3, :3])])


def relative_pose_label(T_camera_current, T_camera_future):
    """The 9-number label from the current and the future gripper poses (..., 4, 4) -> (..., 9).

    T_rel = T_current^-1 @ T_future: the future pose in the current gripper frame. Translation in
    metres, then the 6D of T_rel's rotation.
    """
    return pose_to_label(invert_pose(T_camera_current) @ T_camera_future)


def label_to_pose(label):
    """(..., 9) -> (..., 4, 4): the relative transform a label stands for (6D re-orthonormalised)."""
    R = sixd_to_matrix(label[..., 3:9])
    if _torch_tensor(label):
        T = sys.modules["torch"].zeros(label.shape[:-1] + (4, 4), dtype=label.dtype, device=label.device)
    else:
        T = np.zeros(label.shape[:-1] + (4, 4), dtype=label.dtype)
    T[..., :3, :3] = R
    T[..., :3, 3] = label[..., :3]
    T[..., 3, 3] = 1.0
    return T


def apply_label(T_camera_current, label):
    """The future gripper pose a label predicts: T_current @ T_rel, (..., 4, 4)."""
    return T_camera_current @ label_to_pose(label)
