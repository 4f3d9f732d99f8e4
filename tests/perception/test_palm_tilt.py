"""A monocular detector gets the hand's depths within itself wrong: on the seed-5 synthetic clips
MediaPipe's palm was tilted 17-49 degrees off, frame after frame, and the label's translation,
expressed in the gripper's frame, turned with it. Where a depth map measures the frames as seen,
the palm is tilted to the depths measured at the wrist and knuckles, every keypoint kept on its
ray (`lifting.tilt_to_measured_depth`)."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.lifting import (
    MAX_TILT_TURN_DEG,
    PALM_TILT_POINTS,
    PALM_WIDTH_RATIO,
    palm_normal,
    palm_tilts,
    palm_width_ratio,
    project,
    tilt_to_measured_depth,
)
from embodiswap.robots.geometry import MIDDLE_MCP, WRIST, geodesic_deg, rot_x, rot_y
from embodiswap.robots.hand import POSES, HandShape, keypoints_world
from embodiswap.robots.retarget import hand_frame

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
T = 6
OFFSET = 0.008  # the map sees the skin this far in front of the joint centres


def _true_hands() -> np.ndarray:
    """(T, 21, 3) keypoints of the synthetic hand, palm turned a little more towards the camera each frame."""
    out = []
    for t in range(T):
        pose = np.eye(4)
        pose[:3, :3] = rot_x(np.pi + 0.5 + 0.1 * t) @ rot_y(0.3)
        pose[:3, 3] = (0.02 * t, 0.03, 0.45)
        out.append(keypoints_world(HandShape(), POSES["pinch"], pose))
    return np.stack(out)


def _tilted_wrongly(true: np.ndarray, slope: tuple[float, float]) -> np.ndarray:
    """The detector's hand: each keypoint on its true ray, its depth off by a plane over x and y
    (about the palm's centre): the palm's tilt is wrong, its 2D keypoints right."""
    out = true.copy()
    for t in range(len(true)):
        c = true[t, list(PALM_TILT_POINTS), :2].mean(axis=0)
        z = true[t, :, 2] + (true[t, :, :2] - c) @ np.asarray(slope)
        out[t] = true[t] * (z / true[t, :, 2])[:, None]
    return out


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return geodesic_deg(hand_frame(a, "right")[0][..., :3, :3], hand_frame(b, "right")[0][..., :3, :3])


def test_a_wrongly_tilted_palm_is_turned_to_the_measured_depths_on_its_rays():
    true = _true_hands()
    fitted = _tilted_wrongly(true, (0.6, -0.5))
    rng = np.random.default_rng(0)
    measured = (true[..., 2] - OFFSET + rng.normal(0, 0.001, (T, 21))).astype(np.float32)
    valid = np.ones(T, bool)
    out, tilted = tilt_to_measured_depth(fitted, valid, measured, K, surface_offset_m=OFFSET)
    assert tilted.all()
    before, after = _angle_deg(fitted, true), _angle_deg(out, true)
    assert before.min() > 15 and after.max() < 3, (before, after)
    # every keypoint stays where it was seen, and the palm's distance where it was put
    np.testing.assert_allclose(project(out, K), project(fitted, K), atol=1e-6)
    palm = list(PALM_TILT_POINTS)
    np.testing.assert_allclose(out[:, palm, 2].mean(axis=1), fitted[:, palm, 2].mean(axis=1), atol=2e-3)


def test_palm_points_on_the_background_or_hidden_are_left_out_of_the_tilt():
    true = _true_hands()
    fitted = _tilted_wrongly(true, (0.6, -0.5))
    measured = (true[..., 2] - OFFSET).astype(np.float32)
    measured[0, PALM_TILT_POINTS[1]] += 0.4  # a knuckle's pixel on the table behind the hand
    measured[1, PALM_TILT_POINTS[3]] -= 0.03  # a knuckle hidden behind a curled finger nearer the camera
    measured[2, PALM_TILT_POINTS[2]] = np.nan  # a knuckle outside the image
    out, tilted = tilt_to_measured_depth(fitted, np.ones(T, bool), measured, K, surface_offset_m=OFFSET)
    assert tilted[:3].all() and _angle_deg(out[:3], true[:3]).max() < 3, _angle_deg(out[:3], true[:3])


def test_frames_with_too_few_points_no_hand_or_a_squashed_palm_are_left_as_they_were():
    true = _true_hands()
    fitted = _tilted_wrongly(true, (0.6, -0.5))
    measured = (true[..., 2] - OFFSET).astype(np.float32)
    valid = np.ones(T, bool)
    valid[0] = False
    measured[1, list(PALM_TILT_POINTS)[:2]] = np.nan  # three palm points: fewer than four
    # frame 2: the hand as fitted is right, but its palm points' pixels lie on a held object's face
    # that slopes steeply away along the hand: tilted to it, the palm would be 1.8x as long
    fitted[2] = true[2]
    pts = list(PALM_TILT_POINTS)
    along = true[2, MIDDLE_MCP, :2] - true[2, WRIST, :2]
    along /= np.linalg.norm(along)
    c = true[2, pts, :2].mean(axis=0)
    measured[2, pts] = true[2, pts, 2] - OFFSET + 1.5 * (true[2, pts, :2] - c) @ along
    out, tilted = tilt_to_measured_depth(fitted, valid, measured, K, surface_offset_m=OFFSET)
    assert not tilted[:3].any() and tilted[3:].all()
    np.testing.assert_array_equal(out[:3], fitted[:3])
    assert PALM_WIDTH_RATIO[0] <= palm_width_ratio(fitted[2]) <= PALM_WIDTH_RATIO[1]


def test_the_synthetic_hands_palm_has_a_hands_proportions():
    """`PALM_WIDTH_RATIO` holds the hand the tests and the synthetic source draw, in any pose."""
    for name, angles in POSES.items():
        r = palm_width_ratio(keypoints_world(HandShape(), angles, np.eye(4)))
        assert PALM_WIDTH_RATIO[0] <= r <= PALM_WIDTH_RATIO[1], (name, r)


def test_a_tilt_that_would_turn_the_palm_far_is_refused():
    """A detection that far off is most often palm for back (a flip), which a tilt does not mend:
    beyond `MAX_TILT_TURN_DEG` the frame is left as it was (taken when the limit is lifted)."""
    true = _true_hands()
    fitted = _tilted_wrongly(true, (0.0, -3.0))  # the palm turned 64-100 degrees
    measured = (true[..., 2] - OFFSET).astype(np.float32)
    turn = np.degrees(np.arccos(np.clip(np.sum(palm_normal(fitted) * palm_normal(true), axis=-1), -1, 1)))
    assert (turn > MAX_TILT_TURN_DEG).all()
    out, tilted = tilt_to_measured_depth(fitted, np.ones(T, bool), measured, K, surface_offset_m=OFFSET)
    assert not tilted.any()
    np.testing.assert_array_equal(out, fitted)
    _, tilted = tilt_to_measured_depth(fitted, np.ones(T, bool), measured, K, surface_offset_m=OFFSET, max_turn_deg=180.0)
    assert tilted.all()
    # the turn the depth map asks for (what `retarget.max_palm_turn_deg` judges), and none where not valid
    new, asked = palm_tilts(fitted, np.arange(T) > 0, measured, K, surface_offset_m=OFFSET)
    assert np.isnan(asked[0]) and np.isnan(new[0]).all()
    np.testing.assert_allclose(asked[1:], turn[1:], atol=3.0)
