"""The MediaPipe hand backend's crop pass: small hands the whole frame misses, one detection per hand."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from embodiswap.models.hands.lifting import Detection, project
from embodiswap.models.hands.mediapipe import (
    CROP_TILES,
    DEFAULT_MODEL_PATH,
    MediaPipeHands,
    crop_boxes,
    cut_by_crop,
    merge_duplicates,
)
from embodiswap.models.protocols import ClipFrames
from embodiswap.storage.video import pinhole_from_fov, read_video

needs_model = pytest.mark.skipif(
    not DEFAULT_MODEL_PATH.is_file(), reason=f"{DEFAULT_MODEL_PATH} missing: run `make mediapipe-model`"
)

SHRINK, W, H = 0.4, 640, 480


@pytest.fixture(scope="module")
def small_hand(shared_data):
    """The real photo (480x360, a right hand with tongs) shrunk to 40% and pasted near the bottom
    right of a grey 640x480 frame: the hand is ~24 px wrist to middle knuckle, and where the
    photo's own hand should land."""
    photo = read_video(shared_data / "images" / "wilor_ego_kitchen.jpg")[0][0]
    (full,) = MediaPipeHands(crop_tiles=()).detect(ClipFrames("photo", photo[None], pinhole_from_fov(480, 360, 80.0), 30.0))[0]
    small = cv2.resize(photo, None, fx=SHRINK, fy=SHRINK, interpolation=cv2.INTER_AREA)
    h, w = small.shape[:2]
    x0, y0 = W - w - 40, H - h - 30
    canvas = np.full((H, W, 3), 128, np.uint8)
    canvas[y0:y0 + h, x0:x0 + w] = small
    expected_uv = (full.uv + 0.5) * SHRINK - 0.5 + np.array([x0, y0])
    return ClipFrames("small", canvas[None], pinhole_from_fov(W, H, 80.0), 30.0), expected_uv


@needs_model
def test_the_crop_pass_finds_a_small_hand_the_whole_frame_misses(small_hand):
    clip, expected = small_hand
    assert MediaPipeHands(crop_tiles=()).detect(clip) == [[]]  # too small for the whole frame's palm detector
    for when in ("always", "missing"):
        (det,) = MediaPipeHands(crop_when=when).detect(clip)[0]  # one detection, from a crop
        size = np.linalg.norm(expected[9] - expected[0])
        # in the whole frame's pixels, where the photo's hand is (the 24 px hand's fingers are fitted
        # less well than at full size: 0.4 hand sizes off on average, the wrist 0.3)
        assert np.linalg.norm(det.uv[0] - expected[0]) < 0.5 * size
        assert np.linalg.norm(det.uv - expected, axis=1).mean() < 0.6 * size
        # lifted with the whole frame's K: the 3D keypoints project onto the 2D ones
        np.testing.assert_allclose(project(det.xyz, np.asarray(clip.K)), det.uv, atol=0.05)
        assert det.side > 0  # the side cue of the whole frame (the hand is right of its centre)
    track = MediaPipeHands()(clip)
    assert track.valid.tolist() == [True] and track.hand == "right"


@needs_model
def test_a_large_hand_seen_whole_and_in_crops_is_one_detection(shared_data):
    rgb, fps = read_video(shared_data / "images" / "wilor_ego_kitchen.jpg")
    photo = ClipFrames("photo", rgb, pinhole_from_fov(480, 360, 80.0), fps)
    (whole,) = MediaPipeHands(crop_tiles=()).detect(photo)[0]
    (det,) = MediaPipeHands(crop_when="always").detect(photo)[0]  # crops on a frame with a hand found
    np.testing.assert_allclose(det.uv, whole.uv)  # the whole frame's detection is the one kept


def _det(x: float, y: float, size: float, score: float) -> Detection:
    """A hand-shaped blob: wrist at (x, y), middle knuckle `size` px above, fingers up to 2 sizes."""
    uv = np.column_stack([np.full(21, x), y - np.linspace(0, 2 * size, 21)])
    uv[:, 0] += np.linspace(-0.4, 0.4, 21) * size
    uv[0], uv[9] = (x, y), (x, y - size)
    return Detection(0, uv, np.column_stack([uv, np.ones(21)]), score, 0.0, 0.0)


def test_duplicates_of_one_hand_are_merged_and_other_hands_kept():
    whole = _det(300, 300, 40, 0.5)
    in_crop = _det(310, 290, 25, 0.9)  # a crop's smaller fit inside the same hand, scored higher
    crop_a, crop_b = _det(100, 400, 12, 0.6), _det(102, 401, 12, 0.8)  # a small hand found in two crops
    far = _det(500, 100, 12, 0.3)
    kept = merge_duplicates([whole], [in_crop, crop_a, far, crop_b])
    # the whole frame's detection of a hand wins; of two crops', the better scored
    assert kept[0] is whole and len(kept) == 3
    ids = {id(k) for k in kept}
    assert id(crop_b) in ids and id(far) in ids and id(crop_a) not in ids and id(in_crop) not in ids
    # the whole frame's own detections are never merged with each other
    assert len(merge_duplicates([whole, _det(305, 300, 40, 0.4)], [])) == 2


def test_crop_boxes_and_hands_cut_by_a_crop():
    boxes = crop_boxes(W, H, CROP_TILES)
    assert len(boxes) == 6
    cover = np.zeros((H, W), int)
    for x0, y0, x1, y1 in boxes:
        assert 0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H and x1 - x0 == W // 2
        cover[y0:y1, x0:x1] += 1
    assert (cover >= 1).all()  # the crops cover the frame
    assert crop_boxes(W, H, ((0.4, 0.5, 3),)) == [(0, 240, 256, 480), (192, 240, 448, 480), (384, 240, 640, 480)]
    box = (320, 240, 640, 480)
    inside, at_inner_edge, at_frame_edge = _det(450, 420, 40, 0.9), _det(335, 420, 40, 0.9), _det(620, 470, 40, 0.9)
    assert not cut_by_crop(inside.uv, box, W, H)
    assert cut_by_crop(at_inner_edge.uv, box, W, H)  # the hand goes on beyond the crop's left edge
    assert not cut_by_crop(at_frame_edge.uv + [10, 0], box, W, H)  # the frame's own border cuts nothing


def test_crop_when_is_checked():
    with pytest.raises(ValueError, match="crop_when"):
        MediaPipeHands(crop_when="sometimes")


def test_one_hand_fitted_twice_by_the_whole_frame_is_one_detection(monkeypatch):
    """The landmarker looking for two hands can return one hand twice (the seed-5 synthetic cut
    clip, 4 frames): with one detection per hand the better scored stays, two hands apart both do;
    the segment backend's pass (`crop_one_per_hand=False`) keeps every fit."""
    twice = [_det(300, 300, 40, 0.6), _det(306, 292, 36, 0.8), _det(100, 300, 40, 0.5)]
    monkeypatch.setattr(MediaPipeHands, "_landmarker", lambda self, video_mode=None: type("L", (), {"close": lambda s: None})())
    monkeypatch.setattr(MediaPipeHands, "_detect_in", lambda self, lm, frame, box, t, stamp, K: [
        Detection(t, d.uv, d.xyz, d.score, d.chirality, d.side) for d in twice])
    clip = ClipFrames("c", np.zeros((2, H, W, 3), np.uint8), pinhole_from_fov(W, H, 80.0), 30.0)
    for dets in MediaPipeHands(crop_tiles=(), workers=1).detect(clip):
        assert sorted(d.score for d in dets) == [0.5, 0.8]
    for dets in MediaPipeHands(crop_tiles=(), crop_one_per_hand=False, workers=1).detect(clip):
        assert len(dets) == 3
