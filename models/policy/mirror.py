"""Horizontal-flip mirroring of the policy's samples: labels, camera-frame poses, points, intrinsics.

The label and pose maths itself (6D, relative-pose labels, inversion) is `embodiswap.robots.geometry`.
All functions take torch tensors or numpy arrays with any leading batch shape and return the
same kind. Poses are 4x4 homogeneous transforms in metres; `T_camera_gripper` is the gripper's
pose in the camera frame (OpenCV camera: x right, y down, z forward).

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

import numpy as np
import torch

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
