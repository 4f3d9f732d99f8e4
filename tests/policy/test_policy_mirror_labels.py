"""6D rotations, relative-pose labels, geodesic errors and the horizontal-flip mirroring."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from embodiswap.models.policy.mirror import flip_intrinsics, flip_label, flip_point, flip_pose
from embodiswap.robots.geometry import (
    apply_label,
    geodesic_deg,
    label_to_pose,
    matrix_to_6d,
    relative_pose_label,
    rot_axis,
    sixd_to_matrix,
)


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)  # fmt: skip


def make_pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_6d_round_trip_numpy_and_torch():
    R = random_rotations(200, np.random.default_rng(0))
    back = sixd_to_matrix(matrix_to_6d(R))
    np.testing.assert_allclose(back, R, atol=1e-12)
    Rt = torch.as_tensor(R)
    torch.testing.assert_close(sixd_to_matrix(matrix_to_6d(Rt)), Rt)
    # Any non-degenerate 6 numbers give a proper rotation.
    M = sixd_to_matrix(np.random.default_rng(1).normal(size=(100, 6)))
    np.testing.assert_allclose(M.swapaxes(1, 2) @ M, np.broadcast_to(np.eye(3), M.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(M), 1.0, atol=1e-12)


def test_label_of_known_motion_and_applying_it():
    T_cur = make_pose(rot_axis([0, 0, 1], math.pi / 2), [0.1, 0.0, 0.5])
    T_fut = T_cur @ make_pose(rot_axis([1, 0, 0], math.radians(30)), [0.02, -0.01, 0.03])
    label = relative_pose_label(T_cur, T_fut)
    np.testing.assert_allclose(label[:3], [0.02, -0.01, 0.03], atol=1e-12)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    np.testing.assert_allclose(label[3:], [1, 0, 0, 0, c, s], atol=1e-12)
    np.testing.assert_allclose(apply_label(T_cur, label), T_fut, atol=1e-12)
    assert geodesic_deg(label_to_pose(label)[:3, :3], np.eye(3)) == pytest.approx(30.0)
    # No motion is translation 0 and the identity's 6D.
    np.testing.assert_allclose(relative_pose_label(T_cur, T_cur), [0, 0, 0, 1, 0, 0, 0, 1, 0], atol=1e-12)


def test_geodesic_degrees_batched_torch():
    R = torch.as_tensor(np.stack([rot_axis([0, 1, 0], math.radians(a)) for a in (0, 45, 90, 180)]))
    torch.testing.assert_close(geodesic_deg(R, torch.eye(3, dtype=R.dtype).expand(4, 3, 3)), torch.tensor([0.0, 45.0, 90.0, 180.0], dtype=R.dtype), atol=1e-4, rtol=0)


# --------------------------------------------------------------------------- the flip

# A two-finger gripper as points in its own frame (the hand frame's axes: x thumb to fingers, z the
# palm normal / approach): the thumb-side jaw and the finger-side jaw at different distances on x,
# the approach point on z, and the two faces of the flat gripper at +-y. Turning it front to back
# (y -> -y, the faces swap) is its one mirror symmetry, so a proper pose fits the mirrored points
# only with the faces swapped.
GRIPPER_POINTS = np.array([[-0.03, 0, 0], [0.05, 0, 0], [0, 0, 0.1], [0, 0.02, 0.03], [0, -0.02, 0.03], [0, 0, 0]])
FACE_SWAP = [0, 1, 2, 4, 3, 5]


def fit_pose(model: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """The proper rigid transform mapping the gripper's points onto observed points (as a set)."""
    best = None
    for order in (list(range(len(model))), FACE_SWAP):
        P, Q = model[order], observed
        pc, qc = P.mean(0), Q.mean(0)
        U, _, Vt = np.linalg.svd((P - pc).T @ (Q - qc))
        R = Vt.T @ U.T
        if np.linalg.det(R) < 0:
            continue  # a reflection, not a pose
        T = make_pose(R, qc - R @ pc)
        resid = np.abs((P @ R.T + T[:3, 3]) - Q).max()
        if best is None or resid < best[0]:
            best = (resid, T)
    assert best is not None and best[0] < 1e-9, "no proper pose fits the mirrored gripper"
    return best[1]


def project(K, p):
    uvw = p @ K.T
    return uvw[:, :2] / uvw[:, 2:], p[:, 2]


def backproject(K, uv, z):
    x = (uv[:, 0] - K[0, 2]) / K[0, 0] * z
    y = (uv[:, 1] - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=1)


def flip_through_the_image(K, width, points):
    """Mirror 3D points the way the image flip does: project, flip the pixel column, back-project."""
    uv, z = project(K, points)
    uv_flipped = np.stack([(width - 1) - uv[:, 0], uv[:, 1]], axis=1)
    return backproject(flip_intrinsics(K, width), uv_flipped, z)


@pytest.mark.parametrize("seed", range(5))
def test_flipped_label_matches_label_of_flipped_geometry(seed):
    rng = np.random.default_rng(seed)
    width = 640
    K = np.array([[600.0, 0, 301.3], [0, 610.0, 242.7], [0, 0, 1]])
    R = random_rotations(2, rng)
    T_cur = make_pose(R[0], rng.uniform([-0.2, -0.1, 0.5], [0.2, 0.1, 0.9]))
    T_fut = make_pose(R[1], T_cur[:3, 3] + rng.uniform(-0.1, 0.1, 3))
    location = rng.uniform([-0.2, -0.2, 0.4], [0.2, 0.2, 0.8])
    label = relative_pose_label(T_cur, T_fut)

    # The scene as a horizontally flipped image shows it: every point through the image.
    pts_cur = GRIPPER_POINTS @ T_cur[:3, :3].T + T_cur[:3, 3]
    pts_fut = GRIPPER_POINTS @ T_fut[:3, :3].T + T_fut[:3, 3]
    flipped_cur = flip_through_the_image(K, width, pts_cur)
    flipped_fut = flip_through_the_image(K, width, pts_fut)
    flipped_loc = flip_through_the_image(K, width, location[None])[0]
    np.testing.assert_allclose(flipped_loc, flip_point(location), atol=1e-9)

    # The gripper poses recomputed from the mirrored points, and the label from those poses.
    T_cur_f, T_fut_f = fit_pose(GRIPPER_POINTS, flipped_cur), fit_pose(GRIPPER_POINTS, flipped_fut)
    recomputed = relative_pose_label(T_cur_f, T_fut_f)

    np.testing.assert_allclose(flip_label(label), recomputed, atol=1e-9)
    np.testing.assert_allclose(flip_pose(T_cur), T_cur_f, atol=1e-9)  # the proprioception
    assert np.linalg.det(flip_pose(T_cur)[:3, :3]) == pytest.approx(1.0)
    # Flipping twice gives everything back; torch and numpy agree.
    np.testing.assert_allclose(flip_label(flip_label(label)), label)
    torch.testing.assert_close(flip_label(torch.as_tensor(label)), torch.as_tensor(flip_label(label)))
    torch.testing.assert_close(flip_pose(torch.as_tensor(T_cur)), torch.as_tensor(flip_pose(T_cur)))


def test_flip_matches_the_pipeline_left_hand_frame():
    """A mirrored right hand is a left hand: its pipeline frame is the flipped pose, its label the flipped label."""
    from embodiswap.robots.retarget import hand_frame

    rng = np.random.default_rng(7)
    # A plausible right hand: wrist, thumb chain, four finger chains, in a random pose in front of the camera.
    local = np.zeros((21, 3))
    local[1:5] = [[0.02, 0.02 * i, 0.0] for i in range(1, 5)]
    for f, x in enumerate((0.04, 0.015, -0.01, -0.03)):
        local[5 + 4 * f : 9 + 4 * f] = [[x, 0.08 + 0.025 * i, 0.0] for i in range(4)]
    local += rng.normal(0, 0.003, local.shape)
    poses = [make_pose(R, t) for R, t in zip(random_rotations(2, rng), [[0.05, 0.0, 0.6], [0.1, -0.05, 0.55]])]
    kp = [local @ T[:3, :3].T + T[:3, 3] for T in poses]
    T_right = [hand_frame(k, "right")[0] for k in kp]
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    T_left = [hand_frame(flip_through_the_image(K, 640, k), "left")[0] for k in kp]
    for a, b in zip(T_right, T_left):
        np.testing.assert_allclose(flip_pose(a), b, atol=1e-9)
    np.testing.assert_allclose(
        flip_label(relative_pose_label(T_right[0], T_right[1])), relative_pose_label(T_left[0], T_left[1]), atol=1e-9
    )
