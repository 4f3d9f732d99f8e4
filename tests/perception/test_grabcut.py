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


def _fan(best_deg: list[float], prior_deg: float, n: int = 13) -> tuple[np.ndarray, np.ndarray, float]:
    """A fan of n directions from 60 to 200 degrees scoring 1 at `best_deg` (its ties), 0.2 elsewhere."""
    angles = np.deg2rad(np.linspace(60.0, 200.0, n))
    scores = np.full(n, 0.2)
    for b in best_deg:
        scores[np.argmin(np.abs(angles - np.deg2rad(b)))] = 1.0
    return angles, scores, float(np.deg2rad(prior_deg))


def _deg(d: np.ndarray) -> float:
    return float(np.rad2deg(np.arctan2(d[1], d[0])))


def test_forearm_directions_follow_the_run_through_a_frames_ties(monkeypatch):
    # frame 1 scores two directions alike (a sleeve the colour of the floor): alone it takes the
    # tie nearest its prior, within a run the one its neighbours' directions continue
    from embodiswap.models.segmentation.grabcut import _fan_path

    fans = [_fan([95.0], 170.0), _fan([95.0, 165.0], 170.0), _fan([106.0], 170.0)]
    ang = [np.rad2deg(f[0][k]) for f, k in zip(fans, _fan_path(fans))]
    assert abs(ang[1] - ang[0]) < 15 and abs(ang[2] - ang[1]) < 15
    assert abs(np.rad2deg(fans[1][0][_fan_path(fans[1:2])[0]]) - 165.0) < 12  # alone: nearest the prior

    g = GrabCutMask(detector=None)
    monkeypatch.setattr(g, "forearm_fan", lambda uv, H, W, hand, rgb=None: fans[int(uv[0, 0])])
    clip = ClipFrames("fans", np.zeros((4, 24, 32, 3), np.uint8), pinhole_from_fov(32, 24, 70.0), 30.0)
    uv = np.zeros((4, 21, 2))
    uv[:3, 0, 0] = [0, 1, 2]
    d = g.forearm_directions(clip, uv, np.array([True, True, True, False]), "right")
    assert abs(_deg(d[1]) - _deg(d[0])) < 15 and np.isnan(d[3]).all()
    # a run cut by a frame without the hand: frame 1 is a run of its own again
    uv[2, 0, 0] = 1
    d = g.forearm_directions(clip, uv, np.array([False, True, False, False]), "right")
    assert abs(_deg(d[1]) - 165.0) < 12 and np.isnan(d[[0, 2, 3]]).all()
    # and the single-frame direction is the same rule
    assert abs(_deg(g.forearm_direction(uv[1], 24, 32, "right", clip.rgb[1])) - 165.0) < 12


def test_hand_masks_draw_each_frame_along_the_tracks_directions(monkeypatch):
    clip, truth, uv = drawn_clip(T=3)
    g = GrabCutMask(detector=None)
    want = g.forearm_directions(clip, uv, np.ones(3, bool), "right")
    seen = {}
    real = g.frame_mask

    def frame_mask(rgb, uv_t, hand=None, direction=None):
        seen[int(round(uv_t[0, 0]))] = direction
        return real(rgb, uv_t, hand, direction)

    monkeypatch.setattr(g, "frame_mask", frame_mask)
    g.hand_masks(clip, uv, np.ones(3, bool), "right")
    assert len(seen) == 3
    for t in range(3):
        np.testing.assert_allclose(seen[int(round(uv[t, 0, 0]))], want[t])
