"""The hand's distance along a track is smoothed (running median, then Gaussian, in log depth):
the detector's per-frame size changes make a monocular hand's depth jump, which goes straight
into the relative-pose labels; the 2D keypoints and the hand's shape in depth stay."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.lifting import Detection, backproject, project, smooth_hand_depth
from embodiswap.models.hands.mediapipe import track_hands

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
T = 24


def _hand_at(depth_m: float, x_m: float) -> np.ndarray:
    """(21, 3) a flat-ish hand 9 cm long at `depth_m`, metres, camera frame."""
    rng = np.random.default_rng(0)
    offsets = np.c_[rng.uniform(-0.04, 0.04, (21, 2)), rng.uniform(-0.01, 0.01, 21)]
    offsets[0] = (0.0, 0.05, 0.0)  # wrist below the knuckles
    return offsets + [x_m, 0.0, depth_m]


def _true_and_noisy() -> tuple[np.ndarray, np.ndarray]:
    """True (T, 21, 3) keypoints moving 1 cm a frame sideways and slowly away, and the
    detections' depth with per-frame size errors (+-15%) and two outlier frames (x1.6)."""
    rng = np.random.default_rng(1)
    true = np.stack([_hand_at(0.5 + 0.004 * t, -0.1 + 0.01 * t) for t in range(T)])
    scale = np.exp(rng.normal(0.0, 0.15, T))
    scale[[7, 16]] = 1.6
    return true, true[..., 2] * scale[:, None]


def test_smoothing_steadies_the_depth_and_keeps_the_shape():
    true, z_noisy = _true_and_noisy()
    valid = np.ones(T, bool)
    z = smooth_hand_depth(z_noisy, valid, sigma_frames=3.0, median_frames=7)
    err_before = np.abs(z_noisy[:, 9] - true[:, 9, 2]).mean()
    err_after = np.abs(z[:, 9] - true[:, 9, 2]).mean()
    assert err_after < 0.4 * err_before
    # relative motion over 6 frames (what a label measures) is much closer to the truth
    k = 6
    d_true = true[k:, 9, 2] - true[:-k, 9, 2]
    assert np.abs((z[k:, 9] - z[:-k, 9]) - d_true).mean() < 0.4 * np.abs((z_noisy[k:, 9] - z_noisy[:-k, 9]) - d_true).mean()
    # one factor per frame: the hand's shape in depth is kept (ratios between keypoints)
    np.testing.assert_allclose(z / z[:, :1], z_noisy / z_noisy[:, :1], rtol=1e-9)
    # off is off, and invalid frames are left alone
    np.testing.assert_allclose(smooth_hand_depth(z_noisy, valid, 0.0, 1), z_noisy)
    gap = valid.copy()
    gap[10:12] = False
    np.testing.assert_allclose(smooth_hand_depth(z_noisy, gap, 3.0, 7)[10:12], z_noisy[10:12])


def test_track_hands_smooths_the_dominant_hands_depth_by_default():
    true, z_noisy = _true_and_noisy()
    per_frame = []
    for t in range(T):
        uv = project(true[t], K)
        xyz = backproject(uv, z_noisy[t], K)
        per_frame.append([Detection(t, uv, xyz, 0.9, 0.0, 0.5)])
    kw = dict(num_frames=T, width=640, K=K, hand="right", smooth_sigma_frames=0, orientation_flip_deg=0)
    raw = track_hands(per_frame, **kw, depth_smooth_sigma_frames=0, depth_median_frames=1)
    smooth = track_hands(per_frame, **kw)
    assert raw.valid.all() and smooth.valid.all()
    err = lambda tr: np.abs(tr.keypoints_3d[:, 9, 2] - true[:, 9, 2]).mean()  # noqa: E731
    assert err(smooth) < 0.4 * err(raw)
    np.testing.assert_allclose(smooth.keypoints_2d, raw.keypoints_2d, atol=1e-3)  # the 2D keypoints stay
