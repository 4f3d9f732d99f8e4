"""The whole actor is masked: both hands and forearms; the dominant arm's part is kept apart."""

from __future__ import annotations

import numpy as np
from perception_scenes import drawn_hand, right_hand_shape, textured_background

from embodiswap.models.hands.lifting import ActorHandTrack, project
from embodiswap.models.protocols import ClipFrames
from embodiswap.models.segmentation.grabcut import GrabCutMask
from embodiswap.storage.video import pinhole_from_fov


def test_both_hands_are_masked_and_the_dominant_part_is_the_right_arm():
    W, H, T = 320, 240, 3
    K = pinhole_from_fov(W, H, 70.0)
    bg = textured_background(H, W, seed=4)
    right_uv = project(right_hand_shape() + np.array([0.06, 0.0, 0.35]), K)
    left_uv = project(right_hand_shape() * [-1.0, 1.0, 1.0] + np.array([-0.07, 0.0, 0.35]), K)
    rgb, right_mask = drawn_hand(right_uv, bg, forearm_to=(W * 1.05, H * 1.15))
    rgb, left_mask = drawn_hand(left_uv, rgb, forearm_to=(-W * 0.05, H * 1.15))
    left_mask &= ~right_mask
    clip = ClipFrames("two-hands", np.repeat(rgb[None], T, 0), K, 30.0)
    valid = np.ones(T, bool)
    track = ActorHandTrack(
        keypoints_2d=np.repeat(right_uv[None], T, 0).astype(np.float32), keypoints_3d=np.zeros((T, 21, 3), np.float32),
        valid=valid, camera_pose=np.tile(np.eye(4), (T, 1, 1)), hand="right", confidence=valid.astype(np.float32),
        other_keypoints_2d=np.repeat(left_uv[None], T, 0).astype(np.float32), other_valid=valid,
    )
    whole, dominant = GrabCutMask(detector=None).split_masks(clip, track)
    cover = lambda m, truth: (m[1] & truth).sum() / truth.sum()  # noqa: E731
    assert cover(whole, right_mask) > 0.8 and cover(whole, left_mask) > 0.8
    assert cover(dominant, right_mask) > 0.8 and cover(dominant, left_mask) < 0.05
    # without the other hand's keypoints most of the left arm stays (GrabCut grows a little
    # into touching skin of the same colour): the whole-actor mask needs the other hand
    only = GrabCutMask(detector=None)(clip, ActorHandTrack(**{**track.__dict__, "other_valid": np.zeros(T, bool)}))
    assert cover(only, left_mask) < 0.5
