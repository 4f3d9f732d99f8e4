"""Retargeting: the paper's hand frame (exact rotation, palm normal kept), aperture, smoothing."""

import numpy as np
import pytest
from hand_samples import right_hand_keypoints

from embodiswap.robots.retarget import SmoothingSettings, aperture, hand_frame, retarget_hand


def _random_rigid(rng):
    A = rng.normal(size=(3, 3))
    Q, R = np.linalg.qr(A)
    Q *= np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Q, rng.normal(size=3)
    return T


def _apply(T, kp):
    return kp @ T[:3, :3].T + T[:3, 3]


def test_right_hand_matches_the_paper_formulas():
    kp = right_hand_keypoints()
    T, ok = hand_frame(kp, "right")
    assert ok
    Gc = (kp[1] + kp[5] + kp[9] + kp[13] + kp[17]) / 5
    Gz = np.cross(kp[5] - kp[0], kp[17] - kp[0])
    Gx = (kp[5] + kp[9] + kp[13] + kp[17]) / 4 - kp[1]
    np.testing.assert_allclose(T[:3, 3], Gc)
    np.testing.assert_allclose(T[:3, 2], Gz / np.linalg.norm(Gz))  # palm normal kept exactly
    # x is G_x made orthogonal to z; y = z x x as in the paper.
    x = Gx - (Gx @ T[:3, 2]) * T[:3, 2]
    np.testing.assert_allclose(T[:3, 0], x / np.linalg.norm(x))
    np.testing.assert_allclose(T[:3, 1], np.cross(T[:3, 2], T[:3, 0]))
    # Palm down: the palm normal points down (out of the palm), x towards the fingers.
    assert T[2, 2] < -0.99 and T[1, 0] > 0.9


def test_left_hand_is_a_rotation_with_the_same_anatomical_axes():
    kp_r = right_hand_keypoints()
    kp_l = kp_r * [-1, 1, 1]  # the mirror image: a left hand, palm down, thumb towards +x
    T, ok = hand_frame(kp_l, "left")
    assert ok
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert R[2, 2] < -0.99  # palm normal still out of the palm (down)
    # The paper's left-hand y, -(G_z x G_x), is kept.
    Gz = np.cross(kp_l[5] - kp_l[0], kp_l[17] - kp_l[0])
    y_paper = -np.cross(Gz / np.linalg.norm(Gz), R[:, 0])
    np.testing.assert_allclose(R[:, 1], y_paper, atol=1e-12)


@pytest.mark.parametrize("hand", ["left", "right"])
def test_frame_moves_with_the_hand_and_stays_orthonormal(hand):
    rng = np.random.default_rng(0)
    kp = right_hand_keypoints() * ([-1, 1, 1] if hand == "left" else 1)
    T0, _ = hand_frame(kp, hand)
    Ts = np.stack([_random_rigid(rng) for _ in range(20)])
    kps = np.stack([_apply(T, kp) for T in Ts]) + rng.normal(0, 0.004, size=(20, 21, 3))  # 4 mm noise
    T, ok = hand_frame(kps, hand)
    assert ok.all() and T.shape == (20, 4, 4)
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), (20, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    n = np.cross(kps[:, 5] - kps[:, 0], kps[:, 17] - kps[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.testing.assert_allclose(R[:, :, 2], n * (-1 if hand == "left" else 1), atol=1e-12)
    # Without noise the frame is exactly equivariant.
    T_clean, _ = hand_frame(np.stack([_apply(T, kp) for T in Ts]), hand)
    np.testing.assert_allclose(T_clean, Ts @ T0, atol=1e-12)


def test_degenerate_and_invalid_frames():
    kp = np.stack([right_hand_keypoints()] * 3)
    kp[1] = 0.0  # all points together
    res = retarget_hand(kp, "right", valid=np.array([True, True, False]))
    assert res.valid.tolist() == [True, False, False]
    assert np.isnan(res.T_camera_hand[1:]).all() and np.isnan(res.aperture_m[1:]).all()
    with pytest.raises(ValueError, match="hand must be"):
        hand_frame(kp, "both")


def test_aperture_is_thumb_to_index_tip_clamped():
    kp = right_hand_keypoints()
    d = np.linalg.norm(kp[4] - kp[8])
    assert aperture(kp) == pytest.approx(d)
    assert aperture(kp, (0.0, 0.05)) == pytest.approx(min(d, 0.05))
    kp2 = kp.copy()
    kp2[4] = kp2[8] + [0.001, 0, 0]
    assert aperture(kp2, (0.0079, 0.0924)) == pytest.approx(0.0079)
    res = retarget_hand(np.stack([kp, kp2]), "right", aperture_range_m=(0.0079, 0.0924))
    assert res.aperture_m.dtype == np.float32
    np.testing.assert_allclose(res.aperture_m, [min(d, 0.0924), 0.0079], rtol=1e-6)


def test_three_finger_gripper_maps_aperture_to_every_finger():
    from embodiswap.robots.spec import GripperSpec

    g = GripperSpec(kind="three-finger", joints=["finger_1", "finger_2", "middle"],
                    curve=[(0.155, [0.05, 0.05, 0.05]), (0.0, [1.2, 1.2, 1.0])])
    assert g.aperture_range_m == (0.0, 0.155)
    np.testing.assert_allclose(g.joint_values(0.0775), [0.625, 0.625, 0.525])
    np.testing.assert_allclose(g.joint_values([-1.0, 9.0]), [[1.2, 1.2, 1.0], [0.05, 0.05, 0.05]])  # clamped


def _synthetic_clip(n=120, fps=30.0, seed=0, pos_noise_m=0.004):
    """A hand moving smoothly (true poses) and its keypoints with noise."""
    rng = np.random.default_rng(seed)
    kp0 = right_hand_keypoints()
    T0, _ = hand_frame(kp0, "right")
    t = np.arange(n) / fps
    truth = []
    for ti in t:
        a = 0.6 * np.sin(1.3 * ti)
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, [0.15 * np.sin(0.9 * ti), 0.1 * np.cos(0.7 * ti), 0.5 + 0.05 * ti]
        truth.append(T)
    truth = np.stack(truth)
    kps = np.stack([_apply(T, kp0) for T in truth]) + rng.normal(0, pos_noise_m, size=(n, 21, 3))
    return kps, truth @ T0


def _errors(T, truth):
    from embodiswap.robots.ik import pose_error

    e = pose_error(T, truth)
    return e[:, 0].mean(), np.rad2deg(e[:, 1]).mean()


def test_smoothing_is_off_by_default_and_reduces_error_on_synthetic_truth():
    kps, truth = _synthetic_clip()
    raw = retarget_hand(kps, "right")
    assert np.array_equal(raw.T_camera_hand, retarget_hand(kps, "right", smoothing=SmoothingSettings()).T_camera_hand)
    p_raw, r_raw = _errors(raw.T_camera_hand, truth)
    # The zero-lag offline smoother halves both errors; the causal one-euro filter lags on motion,
    # so it helps rotation clearly and position a little.
    for method, gain_p, gain_r in (("slerp", 0.6, 0.4), ("one_euro", 0.95, 0.8)):
        sm = retarget_hand(kps, "right", smoothing=SmoothingSettings(method=method))
        p, r = _errors(sm.T_camera_hand, truth)
        assert p < gain_p * p_raw and r < gain_r * r_raw, (method, p, p_raw, r, r_raw)
        R = sm.T_camera_hand[:, :3, :3]
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)


def test_smoothing_does_not_cross_gaps():
    kps, _ = _synthetic_clip(n=20)
    valid = np.ones(20, bool)
    valid[10] = False
    kps[11:] += [0.5, 0, 0]  # a jump after the gap must not be blended into the frames before it
    sm = retarget_hand(kps, "right", valid=valid, smoothing=SmoothingSettings(method="slerp"))
    raw = retarget_hand(kps, "right", valid=valid)
    assert np.abs(sm.T_camera_hand[:10, 0, 3] - raw.T_camera_hand[:10, 0, 3]).max() < 0.02
    assert np.isnan(sm.T_camera_hand[10]).all()
