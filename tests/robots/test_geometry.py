"""The shared pose maths of robots.geometry: rotations, quaternions, 6D, transforms, keypoints."""

import math
import subprocess
import sys

import numpy as np
import pybullet as pb
import pytest

from embodiswap.robots import geometry as g


def _random_rotations(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([g.rot_axis(rng.normal(size=3), rng.uniform(0, math.pi)) for _ in range(n)])


def test_axis_rotations_agree_with_rodrigues():
    for a in (-2.0, 0.3, math.pi):
        for axis, R in (([1, 0, 0], g.rot_x(a)), ([0, 1, 0], g.rot_y(a)), ([0, 0, 2], g.rot_z(a))):
            np.testing.assert_allclose(R, g.rot_axis(axis, a), atol=1e-12)
    # right-handed: +90 degrees about z takes x to y
    np.testing.assert_allclose(g.rot_z(math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(g.skew([1, 2, 3]) @ [4, 5, 6], np.cross([1, 2, 3], [4, 5, 6]))


def test_rot_log_inverts_rot_axis_including_near_pi():
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(20, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.r_[rng.uniform(0, 3.1, 17), 1e-8, math.pi - 1e-9, math.pi]
    R = np.stack([g.rot_axis(a, t) for a, t in zip(axes, angles)])
    v = g.rot_log(R)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), angles, atol=1e-6)
    back = np.stack([g.rot_axis(x, np.linalg.norm(x)) if np.linalg.norm(x) > 0 else np.eye(3) for x in v])
    np.testing.assert_allclose(back, R, atol=1e-6)
    assert g.rot_log(R[0]).shape == (3,)


def test_quaternion_round_trip_and_pybullet_order():
    R = np.concatenate([_random_rotations(30), [np.eye(3), g.rot_x(math.pi), g.rot_y(math.pi), g.rot_z(math.pi)]])
    q = g.quat_from_matrix(R)
    assert q.shape == (len(R), 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert (q[:, 3] >= 0).all()
    np.testing.assert_allclose(g.matrix_from_quat(q), R, atol=1e-12)
    for Ri, qi in zip(R, q):  # PyBullet reads (x, y, z, w)
        np.testing.assert_allclose(np.reshape(pb.getMatrixFromQuaternion(qi.tolist()), (3, 3)), Ri, atol=1e-6)
    np.testing.assert_allclose(g.quat_from_matrix(g.rot_z(math.pi / 2)), [0, 0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)


def test_frame_from_xz_is_right_handed():
    R = g.frame_from_xz([2, 0, 0], [0.3, 0.2, 1.0])
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 0], [1, 0, 0])
    np.testing.assert_allclose(R[:, 2], np.array([0, 0.2, 1.0]) / np.hypot(0.2, 1.0))


def test_transforms_and_labels_numpy_and_torch():
    torch = pytest.importorskip("torch")
    R = _random_rotations(5, seed=2)
    T = np.stack([g.make_T(r, [0.1 * i, -0.2, 0.5]) for i, r in enumerate(R)])
    np.testing.assert_allclose(g.invert_pose(T) @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    label = g.relative_pose_label(T[:-1], T[1:])
    np.testing.assert_allclose(g.apply_label(T[:-1], label), T[1:], atol=1e-12)
    np.testing.assert_allclose(g.pose_to_label(np.eye(4)), [0, 0, 0, *g.IDENTITY_6D])
    Tt = torch.as_tensor(T)
    lt = g.relative_pose_label(Tt[:-1], Tt[1:])
    assert isinstance(lt, torch.Tensor)
    np.testing.assert_allclose(lt.numpy(), label, atol=1e-12)
    np.testing.assert_allclose(g.geodesic_deg(Tt[:-1, :3, :3], Tt[1:, :3, :3]).numpy(), g.geodesic_deg(R[:-1], R[1:]), atol=1e-9)
    assert g.geodesic_deg(np.eye(3), g.rot_x(math.radians(30))) == pytest.approx(30.0)


def test_keypoint_convention():
    assert g.NUM_KEYPOINTS == len(g.KEYPOINT_NAMES) == 21
    assert [g.KEYPOINT_NAMES[i] for i in (g.WRIST, g.THUMB_CMC, g.INDEX_MCP, g.MIDDLE_MCP, g.RING_MCP, g.PINKY_MCP)] == [
        "wrist", "thumb_cmc", "index_mcp", "middle_mcp", "ring_mcp", "pinky_mcp"]
    assert len(g.FINGER_BONES) == 15 and len(g.HAND_BONES) == 20
    # every keypoint but the wrist has exactly one parent in the skeleton, and the tree reaches the wrist
    parents = dict((c, p) for p, c in g.HAND_BONES)
    assert sorted(parents) == list(range(1, 21))
    for j in range(1, 21):
        while j:
            j = parents[j]
        assert j == g.WRIST


def test_geometry_imports_neither_torch_nor_other_embodiswap_modules():
    code = ("import sys; import embodiswap.robots.geometry; "
            "bad = [m for m in sys.modules if m == 'torch' or (m.startswith('embodiswap.') and m not in "
            "('embodiswap.robots', 'embodiswap.robots.geometry'))]; print(bad); sys.exit(bool(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
