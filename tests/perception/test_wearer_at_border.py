"""The wearer's arms enter a first-person image at its border: a "hand" whose mask is not joined
to the border (an object the detector took for a hand) is not masked as the actor."""

from __future__ import annotations

import dataclasses

import numpy as np
from perception_scenes import object_hand_scene, two_hands_scene

from embodiswap.models.hands.lifting import Detection
from embodiswap.models.segmentation.grabcut import GrabCutMask, reaches_border


def cover(m, truth):
    return (m & truth).sum() / truth.sum()


def _hand_at(x, y, size=20.0):
    """21 keypoints of a hand `size` px across with its wrist at (x, y), fingers up."""
    uv = np.zeros((21, 2))
    uv[:, 0] = x + np.linspace(-0.5, 0.5, 21) * size
    uv[:, 1] = y - np.linspace(0.0, 1.5, 21) * size
    uv[0] = (x, y)
    uv[9] = (x, y - size)
    return uv


def test_reaches_border_follows_the_component_at_the_hand():
    H, W = 100, 160
    uv = _hand_at(80, 50)
    alone = np.zeros((H, W), bool)
    alone[20:55, 65:95] = True
    assert not reaches_border(alone, uv)
    arm = alone.copy()
    arm[50:, 78:86] = True  # a forearm down to the bottom edge
    assert reaches_border(arm, uv)
    elsewhere = alone.copy()
    elsewhere[80:, :20] = True  # something else at the border, not joined to the hand
    assert not reaches_border(elsewhere, uv)
    near = alone.copy()
    near[50:H - 2, 78:86] = True  # within the margin (3 px at this width) of the edge
    assert reaches_border(near, uv)
    assert not reaches_border(np.zeros((H, W), bool), uv)


def test_an_object_tracked_as_the_other_hand_is_not_masked():
    clip, track, object_uv, object_mask = object_hand_scene()
    gc = GrabCutMask(detector=None, temporal=False)
    assert gc.not_wearer_frames(clip, track.other_keypoints_2d, track.other_valid, "left").all()
    whole, dominant = gc.split_masks(clip, track)
    assert cover(whole[0], object_mask) < 0.05
    assert whole[0].sum() > 0 and np.array_equal(whole, dominant)  # the right arm is still the actor
    kept, _ = GrabCutMask(detector=None, temporal=False, wearer_at_border=False).split_masks(clip, track)
    assert cover(kept[0], object_mask) > 0.8


def test_the_wearers_other_hand_stays_masked():
    clip, track, _, _, right_mask, left_mask = two_hands_scene()
    gc = GrabCutMask(detector=None, temporal=False)
    assert not gc.not_wearer_frames(clip, track.other_keypoints_2d, track.other_valid, "left").any()
    whole, _ = gc.split_masks(clip, track)
    assert cover(whole[1], left_mask) > 0.8 and cover(whole[1], right_mask) > 0.8


def test_a_judgement_made_over_the_whole_clip_is_used_as_given(monkeypatch):
    """The segment step judges the other hand's runs once over the whole clip and hands its
    windows the result (`other_not_wearer`): split_masks then does not judge again."""
    clip, track, object_uv, object_mask = object_hand_scene()

    def judge(*a, **k):
        raise AssertionError("judged again")

    monkeypatch.setattr(GrabCutMask, "not_wearer_frames", judge)
    gc = GrabCutMask(detector=None, temporal=False)
    T = len(track.valid)
    kept, _ = gc.split_masks(clip, dataclasses.replace(track, other_not_wearer=np.zeros(T, bool)))
    assert cover(kept[0], object_mask) > 0.8
    flags = np.array([True, False, True])
    part, _ = gc.split_masks(clip, dataclasses.replace(track, other_not_wearer=flags))
    assert [cover(part[t], object_mask) > 0.8 for t in range(T)] == [False, True, False]


def test_a_detection_on_a_track_that_is_not_the_wearers_is_not_masked(monkeypatch):
    """The detector pass finds the object again: where the track judged not the wearer's lies,
    it stays. A single detection, with no track behind it, is not judged (where GrabCut keeps a
    hand but not its sleeve a real hand would be left), so the same object found by the detector
    alone is masked."""
    clip, track, object_uv, object_mask = object_hand_scene()
    T = len(track.valid)

    def detect(self, clip_, rgb, tiles=False):
        if not tiles:  # the recheck on the filled frames: nothing left
            return [[] for _ in rgb]
        return [[Detection(t, np.asarray(object_uv, float), np.zeros((21, 3)), 0.9, 0.0, 0.0)] for t in range(len(rgb))]

    monkeypatch.setattr(GrabCutMask, "_detect", detect)
    gc = GrabCutMask(temporal=False)
    whole, _ = gc.split_masks(clip, track)
    assert all(cover(whole[t], object_mask) < 0.05 for t in range(T))
    alone, _ = gc.split_masks(clip, dataclasses.replace(track, other_valid=np.zeros(T, bool)))
    assert all(cover(alone[t], object_mask) > 0.8 for t in range(T))
