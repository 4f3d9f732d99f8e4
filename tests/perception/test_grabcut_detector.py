"""The GrabCut mask's detector passes: a hand the tracks missed is masked, and a hand a
detector still finds on the filled frame makes the mask grow (the detector is stubbed)."""

from __future__ import annotations

import numpy as np
from perception_scenes import two_hands_scene

from embodiswap.models.hands.lifting import Detection, finger_angle_deg
from embodiswap.models.segmentation.grabcut import GrabCutMask, fill_masked, hull_mask

W, H, T = 320, 240, 3


def _scene():
    return two_hands_scene(W, H, T, other_tracked=False)  # the tracker found only the right hand


def _det(t, uv, score=0.9):
    return Detection(t, np.asarray(uv, float), np.zeros((21, 3)), score, 0.0, 0.0)


def cover(m, truth):
    return (m & truth).sum() / truth.sum()


def test_a_hand_the_tracks_missed_is_masked_and_a_weak_or_covered_one_is_not(monkeypatch):
    clip, track, right_uv, left_uv, right_mask, left_mask = _scene()
    calls = []

    def detect(self, clip_, rgb, tiles=False):
        calls.append(rgb)
        if len(calls) > 1:  # the recheck on the filled frames: nothing left
            return [[] for _ in rgb]
        # frame 0: the left hand; frame 1: the left hand too weak to count (the stub applies
        # no threshold, the pass does); every frame: the right hand, already masked
        found = [[_det(t, right_uv)] for t in range(T)]
        found[0].append(_det(0, left_uv))
        found[1].append(_det(1, left_uv, score=0.1))
        return [[d for d in ds if d.score >= self.detect_score] for ds in found]

    monkeypatch.setattr(GrabCutMask, "_detect", detect)
    whole, dominant = GrabCutMask(temporal=False).split_masks(clip, track)
    assert cover(whole[0], left_mask) > 0.8 and cover(whole[1], left_mask) < 0.5
    assert all(cover(whole[t], right_mask) > 0.8 for t in range(T))
    assert cover(dominant[0], left_mask) < 0.05  # the other hand is not the robot's
    assert len(calls) == 2  # the source frames, then the filled ones once
    assert not np.array_equal(calls[1][0], clip.rgb[0])  # the recheck saw the masked region filled

    plain = GrabCutMask(temporal=False, detector=None).split_masks(clip, track)[0]
    assert cover(plain[0], left_mask) < 0.5


def test_recheck_grows_the_mask_where_a_hand_is_still_found(monkeypatch):
    clip, track, right_uv, left_uv, right_mask, left_mask = _scene()
    seen = []

    def detect(self, clip_, rgb, tiles=False):
        seen.append(rgb)
        # the source pass finds nothing new; on the filled frames the left hand is found at frame 2
        return [[_det(2, left_uv)] if (len(seen) == 2 and t == 2) else [] for t in range(T)]

    monkeypatch.setattr(GrabCutMask, "_detect", detect)
    whole, _ = GrabCutMask(temporal=False, recheck=1).split_masks(clip, track)
    assert cover(whole[2], left_mask) > 0.8 and cover(whole[1], left_mask) < 0.5
    seen.clear()
    whole0, _ = GrabCutMask(temporal=False, recheck=0).split_masks(clip, track)
    assert cover(whole0[2], left_mask) < 0.5 and len(seen) == 1

    # a hand found on the filled frame away from the mask (a cushion) is not the actor's
    far = left_uv - left_uv.min(0) + 2.0  # moved to the top-left corner
    seen.clear()

    def detect_far(self, clip_, rgb, tiles=False):
        seen.append(rgb)
        return [[_det(t, far)] if len(seen) == 2 else [] for t in range(T)]

    monkeypatch.setattr(GrabCutMask, "_detect", detect_far)
    whole_far, _ = GrabCutMask(temporal=False, recheck=1).split_masks(clip, track)
    where = hull_mask(far, H, W, 0.0) > 0
    assert len(seen) == 2 and not whole_far[:, where].any()


def test_fill_masked_changes_only_the_masked_pixels():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (40, 60, 3), dtype=np.uint8)
    mask = np.zeros((40, 60), bool)
    mask[10:20, 20:40] = True
    out = fill_masked(rgb, mask)
    assert np.array_equal(out[~mask], rgb[~mask]) and not np.array_equal(out[mask], rgb[mask])


def test_hull_sure_makes_the_keypoint_hull_sure_foreground():
    import cv2

    _, _, right_uv, *_ = _scene()
    plain, hull = GrabCutMask(hull_sure=0.0), GrabCutMask(hull_sure=0.1)
    a = plain.seeds(right_uv, H, W) == cv2.GC_FGD
    b = hull.seeds(right_uv, H, W) == cv2.GC_FGD
    hull = hull_mask(right_uv, H, W, 0.0) > 0
    assert (a & ~b).sum() == 0 and b[hull].all() and not a[hull].all()


def test_a_hand_hanging_down_the_tracks_missed_is_not_masked(monkeypatch):
    """The left hand turned upside down about its own wrist (fingers hanging down): not the
    wearer's, so the first pass leaves it (GrabCut's own region growing from the tracked right
    hand may still touch it, so the check is on the stubbed detection's place)."""
    clip, track, right_uv, left_uv, right_mask, left_mask = _scene()
    hanging = 2 * left_uv[0] - left_uv  # every keypoint mirrored through the wrist
    assert finger_angle_deg(hanging) > 150 and finger_angle_deg(left_uv) < 60

    def detect(self, clip_, rgb, tiles=False):
        return [[_det(t, hanging)] if t == 0 and len(rgb) == T and rgb is clip.rgb else [] for t in range(len(rgb))]

    monkeypatch.setattr(GrabCutMask, "_detect", detect)
    place = hull_mask(hanging, H, W, 0.0) > 0
    kept = GrabCutMask(temporal=False).split_masks(clip, track)[0]
    masked = GrabCutMask(temporal=False, max_finger_angle_deg=180).split_masks(clip, track)[0]
    assert cover(masked[0], place) > 0.8
    assert cover(kept[0], place) < 0.2


def test_a_found_hand_is_parted_from_the_dominant_arm_along_the_tracks_forearm(monkeypatch):
    """The dominant arm's mask is drawn along its track's forearm directions; a hand the detector
    finds is parted from it along the same ones, not along the frame's own choice."""
    clip, track, right_uv, left_uv, right_mask, left_mask = _scene()

    def detect(self, clip_, rgb, tiles=False):
        return [[_det(t, left_uv)] if len(rgb) and t == 0 else [] for t in range(len(rgb))]

    monkeypatch.setattr(GrabCutMask, "_detect", detect)
    g = GrabCutMask(temporal=False)
    want = g.forearm_directions(clip, track.keypoints_2d, track.valid, track.hand)
    # the track's direction in frame 0 differs from what frame 0 alone would choose
    want[0] = -want[0] if np.allclose(want[0], g.forearm_direction(track.keypoints_2d[0], H, W, "right", clip.rgb[0])) else want[0]
    monkeypatch.setattr(g, "forearm_directions", lambda *a, **k: want.copy())
    seen = []
    real = g.nearer

    def nearer(rgb, uv_a, hand_a, uv_b, hand_b, directions=None):
        seen.append(directions)
        return real(rgb, uv_a, hand_a, uv_b, hand_b, directions)

    monkeypatch.setattr(g, "nearer", nearer)
    g.split_masks(clip, track)
    assert seen and seen[0][0] is None  # the found hand: its own frame's direction
    np.testing.assert_allclose(seen[0][1], want[0])  # the dominant arm: its track's
