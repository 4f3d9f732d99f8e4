"""A monocular hand's distance comes from its apparent size, which a detector's misfit gets wrong
by tens of centimetres (on synthetic clips, MediaPipe put a fist holding a knife at twice its
distance, behind the table, where the composite hid the robot). Where the depth backend measures
the frames as seen, retarget moves the hand along its camera rays to the depth its palm has in
the map; the 2D keypoints stay where they were seen."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.lifting import (
    HAND_DEPTH_POINTS,
    backproject,
    depth_at_keypoints,
    depth_ratio,
    project,
    scale_to_measured_depth,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
T, H, W = 20, 480, 640


def test_depth_at_keypoints_reads_the_nearest_pixel_and_marks_what_it_cannot_read():
    depth = np.arange(2 * H * W, dtype=np.float32).reshape(2, H, W) / 1000.0 + 0.5
    depth[1, 10, 20] = np.inf
    depth[1, 11, 20] = 0.0
    uv = np.zeros((2, 21, 2))
    uv[:, :, 0], uv[:, :, 1] = 100.0, 50.0
    uv[0, 1] = (100.4, 50.6)  # rounds to (100, 51)
    uv[0, 2] = (-1.0, 50.0)  # outside the image
    uv[0, 3] = (W - 0.2, 50.0)  # rounds to W: outside
    uv[1, 4] = (20.0, 10.0)  # inf depth
    uv[1, 5] = (20.0, 11.0)  # zero depth
    out = depth_at_keypoints(depth, uv, np.array([True, True]))
    assert out.shape == (2, 21) and out.dtype == np.float32
    assert out[0, 0] == depth[0, 50, 100] and out[0, 1] == depth[0, 51, 100]
    assert np.isnan(out[0, 2]) and np.isnan(out[0, 3]) and np.isnan(out[1, 4]) and np.isnan(out[1, 5])
    assert np.isfinite(out[1, 6])
    assert np.isnan(depth_at_keypoints(depth, uv, np.array([False, True]))[0]).all()


def _hands() -> np.ndarray:
    """True (T, 21, 3) keypoints: a hand 9 cm long moving sideways and away, metres."""
    rng = np.random.default_rng(0)
    shape = np.c_[rng.uniform(-0.04, 0.04, (21, 2)), rng.uniform(-0.015, 0.015, 21)]
    shape[0] = (0.0, 0.05, 0.0)
    return np.stack([shape + [-0.1 + 0.01 * t, 0.05, 0.45 + 0.005 * t] for t in range(T)])


def test_the_hand_goes_to_the_measured_distance_along_its_rays():
    true = _hands()
    rng = np.random.default_rng(1)
    # the detector's fit: the right 2D keypoints at 1.8x the distance (and a per-frame size jitter)
    fitted = true * (1.8 * np.exp(rng.normal(0, 0.05, T)))[:, None, None]
    valid = np.ones(T, bool)
    valid[15] = False
    # the depth map sees the skin 8 mm in front of the joints, with 3 mm noise; some points off the map
    measured = (true[..., 2] - 0.008 + rng.normal(0, 0.003, (T, 21))).astype(np.float32)
    measured[:, 8] = 2.0  # a fingertip that lands on the background
    measured[3, list(HAND_DEPTH_POINTS)[:5]] = np.nan  # too few palm points: interpolated from its neighbours
    measured[15] = np.nan
    out, scale = scale_to_measured_depth(fitted, valid, measured, surface_offset_m=0.008)
    palm = list(HAND_DEPTH_POINTS)
    err = np.abs(np.median(out[:, palm, 2], axis=1) - np.median(true[:, palm, 2], axis=1))
    before = np.abs(np.median(fitted[:, palm, 2], axis=1) - np.median(true[:, palm, 2], axis=1))
    measured_frames = valid.copy()
    measured_frames[3] = False
    assert before[valid].min() > 0.25 and err[measured_frames].max() < 0.01, (before[valid].min(), err[measured_frames].max())
    # the frame between measured ones keeps its fitted motion (and the fit's own jitter, 5% here)
    assert err[3] < 0.05
    # the keypoints project where they were seen, and a frame without a hand is left as it was
    np.testing.assert_allclose(project(out[valid], K), project(fitted[valid], K), atol=1e-9)
    np.testing.assert_array_equal(out[15], fitted[15])
    assert scale[15] == 1.0 and 0.5 < scale[3] < 0.6


def test_nothing_measured_leaves_the_hand_as_fitted():
    true = _hands()
    valid = np.ones(T, bool)
    out, scale = scale_to_measured_depth(true, valid, np.full((T, 21), np.nan, np.float32))
    np.testing.assert_array_equal(out, true)
    assert (scale == 1.0).all()


def test_a_backprojected_hand_on_a_depth_map_of_its_own_surface_stays_put():
    """The plumbing's fixed point: keypoints at their true distance over a map of the skin come back
    within the noise of the map (here none: within a millimetre)."""
    true = _hands()
    uv = project(true, K)
    depth = np.full((T, H, W), 3.0, np.float32)
    for t in range(T):
        for (u, v), z in zip(np.floor(uv[t] + 0.5).astype(int), true[t, :, 2]):
            depth[t, v, u] = z - 0.008
    measured = depth_at_keypoints(depth, uv, np.ones(T, bool))
    out, _ = scale_to_measured_depth(backproject(uv, true[..., 2], K), np.ones(T, bool), measured)
    assert np.abs(out - true).max() < 1e-3


def test_depth_ratio_is_the_measured_over_the_fitted_palm_depth_per_frame():
    true = _hands()
    valid = np.ones(T, bool)
    valid[2] = False
    fitted = true * 2.0
    measured = (true[..., 2] - 0.008).astype(np.float32)
    measured[5, :] = np.nan
    r = depth_ratio(fitted, valid, measured)
    assert np.isnan(r[2]) and np.isnan(r[5])
    np.testing.assert_allclose(np.delete(r, [2, 5]), 0.5, rtol=1e-6)
