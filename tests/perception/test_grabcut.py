"""The GrabCut body mask: on a drawn hand with known mask, on the real photo, over time."""

from __future__ import annotations

import numpy as np
import pytest
from perception_scenes import drawn_hand, right_hand_shape, textured_background

from embodiswap.models.hands.lifting import project
from embodiswap.models.hands.mediapipe import DEFAULT_MODEL_PATH, MediaPipeHands
from embodiswap.models.protocols import ClipFrames, HandTrack
from embodiswap.models.registry import load_backend
from embodiswap.models.segmentation.grabcut import GrabCutMask, temporal_vote
from embodiswap.storage.video import pinhole_from_fov, read_video


def _track(uv: np.ndarray, valid: np.ndarray) -> HandTrack:
    T = len(uv)
    return HandTrack(
        keypoints_2d=uv.astype(np.float32),
        keypoints_3d=np.zeros((T, 21, 3), np.float32),
        valid=valid,
        camera_pose=np.tile(np.eye(4), (T, 1, 1)),
        hand="right",
        confidence=valid.astype(np.float32),
    )


def drawn_clip(T: int = 4, W: int = 320, H: int = 240, bent_wrist: bool = True):
    """A right hand drawn over a texture; its forearm runs to a shoulder below the image's
    bottom right (first person, `bent_wrist`) or straight on from the hand."""
    K = pinhole_from_fov(W, H, 70.0)
    bg = textured_background(H, W, seed=3)
    frames, masks, uvs = [], [], []
    for t in range(T):
        uv = project(right_hand_shape() + np.array([0.02 + 0.01 * t, -0.01, 0.35]), K)
        rgb, m = drawn_hand(uv, bg, forearm_to=(W * 1.05, H * 1.15) if bent_wrist else None)
        frames.append(rgb)
        masks.append(m)
        uvs.append(uv)
    return ClipFrames("drawn", np.stack(frames), K, 30.0), np.stack(masks), np.stack(uvs)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_mask_recovers_a_drawn_hand_and_sleeve():
    clip, truth, uv = drawn_clip()
    valid = np.array([True, True, False, True])
    masks = load_backend("segment", "grabcut")(clip, _track(uv, valid))
    assert masks.shape == truth.shape and masks.dtype == bool
    assert not masks[2].any()  # no hand, no mask
    for t in (0, 1, 3):
        assert iou(masks[t], truth[t]) > 0.7, t
    # without GrabCut the seeds alone would be a worse mask: it really grows to the colours
    g = GrabCutMask()
    seeds = g.seeds(uv[0], *truth.shape[1:], g.forearm_direction(uv[0], *truth.shape[1:], "right"))
    from cv2 import GC_FGD, GC_PR_FGD

    assert iou(np.isin(seeds, (GC_FGD, GC_PR_FGD)), truth[0]) < iou(masks[0], truth[0])


def test_straight_forearm_is_found_too():
    # the first-person prior points to the bottom-right shoulder, but the image says the
    # sleeve continues the hand's axis: the direction search follows the image
    clip, truth, uv = drawn_clip(T=1, bent_wrist=False)
    g = GrabCutMask()
    assert iou(g(clip, _track(uv, np.ones(1, bool)))[0], truth[0]) > 0.7
    d_image = g.forearm_direction(uv[0], 240, 320, "right", clip.rgb[0])
    d_prior = g.forearm_direction(uv[0], 240, 320, "right")
    axis = (uv[0, 0] - uv[0, 9]) / np.linalg.norm(uv[0, 0] - uv[0, 9])
    assert d_image @ axis > 0.97 and d_prior @ axis < d_image @ axis


@pytest.mark.skipif(not DEFAULT_MODEL_PATH.is_file(), reason=f"{DEFAULT_MODEL_PATH} missing: run `make mediapipe-model`")
def test_mask_on_the_real_photo_covers_the_keypoints(shared_data):
    rgb, fps = read_video(shared_data / "images" / "wilor_ego_kitchen.jpg")
    clip = ClipFrames("photo", rgb, pinhole_from_fov(480, 360, 80.0), fps)
    hands = MediaPipeHands()(clip)
    mask = GrabCutMask()(clip, hands)[0]
    uv = np.round(hands.keypoints_2d[0]).astype(int)
    inside = mask[np.clip(uv[:, 1], 0, 359), np.clip(uv[:, 0], 0, 479)]
    assert inside.mean() >= 0.9
    assert 0.01 < mask.mean() < 0.4  # the hand and forearm, not the whole image


def test_temporal_vote_removes_one_frame_flicker_and_follows_motion():
    T, H, W = 5, 40, 60
    masks = np.zeros((T, H, W), bool)
    uv = np.zeros((T, 21, 2))
    for t in range(T):
        masks[t, 10:30, 5 + 5 * t : 15 + 5 * t] = True  # a square moving right
        uv[t, :, 0] = 10 + 5 * t
    masks[2, 0:5, 50:55] = True  # a flicker blob in one frame
    masks[3, 12:20, 22:28] = False  # a one-frame hole
    out = temporal_vote(masks, uv, np.ones(T, bool))
    assert not out[2, 0:5, 50:55].any()
    assert out[3, 12:20, 22:28].all()
    assert out[3, 10:30, 20:30].all() and not out[3, :, :18].any()  # shifted, not smeared
