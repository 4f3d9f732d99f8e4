"""The whole actor is masked: both hands and forearms; the dominant arm's part is kept apart."""

from __future__ import annotations

import numpy as np
from perception_scenes import two_hands_scene

from embodiswap.models.hands.lifting import ActorHandTrack
from embodiswap.models.segmentation.grabcut import GrabCutMask


def test_both_hands_are_masked_and_the_dominant_part_is_the_right_arm():
    T = 3
    clip, track, _, _, right_mask, left_mask = two_hands_scene(T=T)
    whole, dominant = GrabCutMask(detector=None).split_masks(clip, track)
    cover = lambda m, truth: (m[1] & truth).sum() / truth.sum()  # noqa: E731
    assert cover(whole, right_mask) > 0.8 and cover(whole, left_mask) > 0.8
    assert cover(dominant, right_mask) > 0.8 and cover(dominant, left_mask) < 0.05
    # without the other hand's keypoints most of the left arm stays (GrabCut grows a little
    # into touching skin of the same colour): the whole-actor mask needs the other hand
    only = GrabCutMask(detector=None)(clip, ActorHandTrack(**{**track.__dict__, "other_valid": np.zeros(T, bool)}))
    assert cover(only, left_mask) < 0.5
