"""Orientation flips fixed at their source: the lifted hand takes the chirality of its label, and
runs of frames whose palm the detector flipped are dropped; both hands reach the mask."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.lifting import Detection, agree_chirality, chirality, consistent_orientation, project
from embodiswap.models.hands.mediapipe import track_hands
from embodiswap.robots.geometry import rot_axis
from embodiswap.robots.retarget import hand_frame

K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])


def right_hand_shape() -> np.ndarray:
    """A metric right hand (21, 3), palm facing +z, fingers curled towards the palm (+z)."""
    p = np.zeros((21, 3))
    # thumb on -x for a right hand seen from its back with fingers along -y; palm normal +z
    bases = {1: (-0.03, -0.02), 5: (-0.025, -0.08), 9: (0.0, -0.085), 13: (0.02, -0.08), 17: (0.04, -0.07)}
    for b, (x, y) in bases.items():
        for k in range(4):
            p[b + k] = (x, y - 0.02 * k, 0.008 * k * k)
    if chirality(p) < 0:  # make it right-handed by construction, whatever the axes above
        p[:, 2] *= -1
    return p


def _detection(world: np.ndarray, frame: int = 0) -> Detection:
    xyz = world + [0.0, 0.0, 0.45]
    return Detection(frame, project(xyz, K), xyz, 0.9, chirality(world), 0.5, 0.0, world)


def test_a_left_shaped_detection_of_a_right_hand_is_lifted_as_a_right_hand():
    right = right_hand_shape() @ rot_axis([0, 1, 0], np.deg2rad(70)).T  # palm nearly edge-on to the camera
    assert chirality(right) > 0
    left = right * [1.0, 1.0, -1.0]  # the detector's mirror image: about the same 2D, depth reversed
    det = _detection(left)
    fixed = agree_chirality(det, "right", K)
    assert fixed.chirality > 0 and chirality(fixed.xyz - fixed.xyz.mean(0)) > 0
    np.testing.assert_allclose(project(fixed.xyz, K), det.uv, atol=1e-6)  # the 2D keypoints stay (snapped)
    R_true = hand_frame(right + [0, 0, 0.45], "right")[0][:3, :3]
    R_before = hand_frame(det.xyz, "right")[0][:3, :3]
    R_after = hand_frame(fixed.xyz, "right")[0][:3, :3]
    ang = lambda A, B: np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1)))  # noqa: E731
    assert ang(R_before, R_true) > 90 and ang(R_after, R_true) < 25  # (perspective: the mirror is not exact)
    assert agree_chirality(_detection(right), "right", K).xyz is not None  # an agreeing one is kept as is


def test_flipped_runs_are_dropped_and_slow_turns_and_long_runs_kept():
    T = 30
    R = np.stack([rot_axis([0, 0, 1], np.deg2rad(2.0 * t)) for t in range(T)])  # a slow real turn
    flip = rot_axis([1, 0, 0], np.pi * 0.9)
    R_bad = R.copy()
    R_bad[10:14] = R[10:14] @ flip  # the detector flips the palm for 4 frames
    valid = np.ones(T, bool)
    keep = consistent_orientation(R_bad, valid, flip_deg=90.0)
    assert not keep[10:14].any() and keep[:10].all() and keep[14:].all()
    assert consistent_orientation(R, valid, flip_deg=90.0).all()
    R_long = R.copy()
    R_long[:12] = R[:12] @ flip  # 12 frames: longer than a detector's flip, kept
    assert consistent_orientation(R_long, valid, flip_deg=90.0, max_flip_frames=8).all()


def test_track_hands_keeps_the_other_hand_for_the_actor_mask():
    right = right_hand_shape()
    per_frame = []
    for t in range(6):
        r = Detection(t, project(right + [0.08, 0.05, 0.45], K), right + [0.08, 0.05, 0.45], 0.9, chirality(right), 0.8, 0.0, right)
        lw = right * [-1.0, 1.0, 1.0]  # a left hand: mirrored in x
        l_ = Detection(t, project(lw + [-0.1, 0.05, 0.45], K), lw + [-0.1, 0.05, 0.45], 0.9, chirality(lw), -0.8, 0.0, lw)
        per_frame.append([r, l_])
    track = track_hands(per_frame, num_frames=6, width=320, K=K, hand="right", smooth_sigma_frames=0)
    assert track.hand == "right" and track.valid.all() and track.other_valid.all()
    assert track.other_keypoints_2d[:, 0, 0].mean() < track.keypoints_2d[:, 0, 0].mean()  # the left hand is left


def _mirrored_detection(world: np.ndarray, W: int) -> Detection:
    """The detection a detector would make of hand `world` in the frame mirrored left to right
    (W pixels wide): the mirror image of the hand, seen by the mirrored camera."""
    from embodiswap.models.hands.lifting import dorsal_cue, side_cue

    Km = K.copy()
    Km[0, 2] = W - 1 - K[0, 2]
    world_m = world * [-1.0, 1.0, 1.0]
    xyz_m = (world + [0.0, 0.0, 0.45]) * [-1.0, 1.0, 1.0]
    uv = project(xyz_m, Km)
    return Detection(0, uv, xyz_m, 0.8, chirality(world_m), side_cue(uv, W), dorsal_cue(uv), world_m)


def test_a_detection_from_the_mirrored_frame_comes_back_as_the_hand_in_the_frame():
    from embodiswap.models.hands.lifting import mirrored_back

    W = 320
    right = right_hand_shape() @ rot_axis([0, 1, 0], np.deg2rad(30)).T
    back = mirrored_back(_mirrored_detection(right, W), W)
    direct = _detection(right)
    np.testing.assert_allclose(back.uv, direct.uv, atol=1e-9)
    np.testing.assert_allclose(back.xyz, direct.xyz, atol=1e-12)
    assert back.chirality > 0 and np.isclose(back.chirality, chirality(right))
    np.testing.assert_allclose(back.world, right, atol=1e-12)


def test_the_other_hands_fit_gives_way_to_the_mirrored_frames_fit_of_the_hand():
    """A right hand fitted as a left one with thumb and little finger swapped (its shape left-
    handed) is replaced by the mirrored frame's fit when that one is right-handed; with no such
    fit (or a left-handed one) the depth is mirrored as before, and a right-handed fit is kept."""
    from embodiswap.models.hands.lifting import mirrored_back

    right = right_hand_shape() @ rot_axis([0, 1, 0], np.deg2rad(30)).T
    swap = [0, 17, 18, 19, 20, 13, 14, 15, 16, 9, 10, 11, 12, 5, 6, 7, 8, 1, 2, 3, 4]
    wrong = right[swap]  # the other hand's keypoints on this hand: a left-handed shape
    assert chirality(wrong) < 0
    det = _detection(wrong)
    det.mirror = mirrored_back(_mirrored_detection(right, 320), 320)
    assert agree_chirality(det, "right", K) is det.mirror
    det.mirror = mirrored_back(_mirrored_detection(wrong, 320), 320)  # the mirror fitted wrongly too
    fallback = agree_chirality(det, "right", K)
    assert fallback is not det.mirror and fallback.chirality > 0
    np.testing.assert_allclose(fallback.uv, det.uv)  # the depth-mirrored lift keeps the 2D keypoints
    good = _detection(right)
    good.mirror = mirrored_back(_mirrored_detection(wrong, 320), 320)
    assert agree_chirality(good, "right", K) is good  # a fit of the right hand stays

