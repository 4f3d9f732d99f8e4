"""Pose maths for the policy's labels: 6D rotations, relative-pose labels, errors, mirroring.

All functions take torch tensors or numpy arrays with any leading batch shape and return the
same kind. Poses are 4x4 homogeneous transforms in metres; `T_camera_gripper` is the gripper's
pose in the camera frame (OpenCV camera: x right, y down, z forward).

The 9-number label (PAPER.md section 4) is [t (3), a1 (3), a2 (3)]: the translation of the relative
transform T_rel = T_current^-1 @ T_future (so it is expressed in the current gripper frame) and
the first two columns of its rotation.

Horizontal flip. Flipping an image about its vertical centre line is the camera seeing the mirror
image of the scene through the reflection M = diag(-1, 1, 1) of its x axis: a point p becomes M p
and the intrinsics' cx becomes (W - 1) - cx. A pose cannot be mirrored as M @ T: M R has
determinant -1, a left-handed frame no rotation represents. One local axis must be reversed too,
and which one is a convention; we take the one the pipeline itself makes. The mirror image of a
right hand is a left hand, and `robots.retarget.hand_frame` builds a left hand's frame so that x
(thumb to fingers) and z (the palm normal, the gripper's approach) are the mirrored ones and y is
reversed: T' = M T S with S = diag(1, -1, 1) in the gripper frame (rotation M R S, proper;
translation M t). A flipped right-hand sample is then labelled exactly as the same motion made by
a left hand, and for the two-finger gripper it is the same physical pose (reversing y turns the
flat gripper front to back, a symmetry of it). Since T_rel' = (M T_n S)^-1 (M T_m S) = S T_rel S,
the label mirrors by conjugation with S, which is what `flip_label` applies.
"""

from __future__ import annotations

import math

import numpy as np
import torch

# 6D of the identity rotation: the label of "no motion" is zeros(3) + IDENTITY_6D.
IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


def _lib(x):
    return torch if isinstance(x, torch.Tensor) else np


def matrix_to_6d(R):
    """Rotation (..., 3, 3) -> 6D (..., 6): its first column then its second column."""
    cols = [R[..., :, 0], R[..., :, 1]]
    return torch.cat(cols, -1) if isinstance(R, torch.Tensor) else np.concatenate(cols, -1)


def sixd_to_matrix(d6, eps: float = 1e-8):
    """6D (..., 6) -> rotation (..., 3, 3) by Gram-Schmidt.

    b1 = a1 / |a1|, b2 = normalise(a2 - (b1 . a2) b1), b3 = b1 x b2; the columns are b1, b2, b3.
    Any 6 numbers whose two halves are not parallel give a proper rotation.
    """
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    if isinstance(d6, torch.Tensor):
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


def invert_pose(T):
    """Inverse of rigid transforms (..., 4, 4) using R^T (no general matrix inverse)."""
    lib = _lib(T)
    R, t = T[..., :3, :3], T[..., :3, 3:]
    Rt = R.swapaxes(-1, -2) if lib is np else R.transpose(-1, -2)
    out = lib.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -(Rt @ t)
    out[..., 3, 3] = 1.0
    return out


def relative_pose_label(T_camera_current, T_camera_future):
    """The 9-number label from the current and the future gripper poses (..., 4, 4) -> (..., 9).

    T_rel = T_current^-1 @ T_future: the future pose in the current gripper frame. Translation in
    metres, then the 6D of T_rel's rotation.
    """
    T_rel = invert_pose(T_camera_current) @ T_camera_future
    return pose_to_label(T_rel)


def pose_to_label(T):
    """(..., 4, 4) -> (..., 9): translation then 6D."""
    parts = [T[..., :3, 3], matrix_to_6d(T[..., :3, :3])]
    return torch.cat(parts, -1) if isinstance(T, torch.Tensor) else np.concatenate(parts, -1)


def label_to_pose(label):
    """(..., 9) -> (..., 4, 4): the relative transform a label stands for (6D re-orthonormalised)."""
    R = sixd_to_matrix(label[..., 3:9])
    if isinstance(label, torch.Tensor):
        T = torch.zeros(label.shape[:-1] + (4, 4), dtype=label.dtype, device=label.device)
    else:
        T = np.zeros(label.shape[:-1] + (4, 4), dtype=label.dtype)
    T[..., :3, :3] = R
    T[..., :3, 3] = label[..., :3]
    T[..., 3, 3] = 1.0
    return T


def apply_label(T_camera_current, label):
    """The future gripper pose a label predicts: T_current @ T_rel, (..., 4, 4)."""
    return T_camera_current @ label_to_pose(label)


def geodesic_deg(R_a, R_b):
    """Angle of R_a^T R_b in degrees, (..., 3, 3) x2 -> (...,): arccos((trace - 1) / 2)."""
    if isinstance(R_a, torch.Tensor):
        tr = (R_a * R_b).sum(dim=(-1, -2))  # trace(R_a^T R_b)
        return torch.rad2deg(torch.arccos(((tr - 1) / 2).clamp(-1.0, 1.0)))
    tr = (R_a * R_b).sum(axis=(-1, -2))
    return np.degrees(np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0)))


# --------------------------------------------------------------------------- horizontal flip

_LABEL_SIGNS = (1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0)
_MIRROR_X4 = np.diag([-1.0, 1.0, 1.0, 1.0])  # M, on the camera (left) side
_REVERSE_Y4 = np.diag([1.0, -1.0, 1.0, 1.0])  # S, on the gripper (right) side


def flip_label(label):
    """Mirror labels (..., 9) for a horizontally flipped image: the label of S T_rel S.

    S t negates the translation's y; of the rotation S R S, column 1 becomes S r1 = (r1x, -r1y, r1z)
    and column 2 becomes -S r2 = (-r2x, r2y, -r2z). Applying it twice is the identity.
    """
    if isinstance(label, torch.Tensor):
        return label * torch.tensor(_LABEL_SIGNS, dtype=label.dtype, device=label.device)
    return label * np.asarray(_LABEL_SIGNS, dtype=label.dtype)


def flip_pose(T):
    """Mirror camera-frame poses (..., 4, 4) for a horizontally flipped image: M T S (see module doc)."""
    M, S = _MIRROR_X4, _REVERSE_Y4
    if isinstance(T, torch.Tensor):
        M = torch.as_tensor(M, dtype=T.dtype, device=T.device)
        S = torch.as_tensor(S, dtype=T.dtype, device=T.device)
    return M @ T @ S


def flip_point(p):
    """Mirror camera-frame points (..., 3): x -> -x."""
    if isinstance(p, torch.Tensor):
        return p * torch.tensor([-1.0, 1.0, 1.0], dtype=p.dtype, device=p.device)
    return p * np.asarray([-1.0, 1.0, 1.0], dtype=p.dtype)


def flip_intrinsics(K, width: int):
    """Intrinsics (3, 3) of the horizontally flipped image of `width` px (pixel centres at integers)."""
    K = np.array(K, dtype=np.float64, copy=True)
    K[0, 2] = (width - 1) - K[0, 2]
    return K


def rotation_about(axis, angle_rad: float) -> np.ndarray:
    """Rotation matrix (3, 3) of `angle_rad` about a unit axis (Rodrigues), for tests and tools."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    Kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * Kx + (1 - math.cos(angle_rad)) * (Kx @ Kx)
