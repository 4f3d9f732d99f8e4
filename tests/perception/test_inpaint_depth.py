"""Temporal background propagation against per-frame OpenCV inpainting; the depth defaults."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from perception_scenes import moving_blob_clip, psnr

from embodiswap.models.protocols import ClipFrames, HandTrack
from embodiswap.models.registry import backend_names, load_backend


@pytest.fixture(scope="module")
def blob():
    rgb, mask, background = moving_blob_clip(frames=10, height=240, width=320, pan_px=1.5)
    return ClipFrames("blob", rgb, np.eye(3), 30.0), mask, background


def test_temporal_beats_per_frame_opencv_inside_the_mask(blob):
    clip, mask, background = blob
    temporal = load_backend("inpaint", "temporal")(clip, mask)
    opencv = load_backend("inpaint", "opencv")(clip, mask)
    p_t, p_o = psnr(temporal, background, mask), psnr(opencv, background, mask)
    assert p_t > p_o + 6.0, (p_t, p_o)
    assert p_t > 25.0
    # pixels away from the mask are untouched
    far = np.stack([cv2.dilate(m.astype(np.uint8), np.ones((17, 17), np.uint8)) == 0 for m in mask])
    assert (temporal[far] == clip.rgb[far]).all()


def test_falls_back_to_opencv_where_no_frame_shows_the_pixel(blob):
    clip, mask, background = blob
    still = np.broadcast_to(mask[3], mask.shape).copy()  # the same hole in every frame
    out = load_backend("inpaint", "temporal")(clip, still)
    inside = still[0]
    assert out.shape == clip.rgb.shape
    # the skin-coloured blob is gone (filled from around the hole), not copied from elsewhere
    assert np.abs(out[3][inside].astype(int) - clip.rgb[3][inside]).mean() > 20


def test_empty_mask_returns_the_frames():
    rgb = np.random.default_rng(0).integers(0, 255, (3, 32, 48, 3), dtype=np.uint8)
    clip = ClipFrames("c", rgb, np.eye(3), 30.0)
    out = load_backend("inpaint", "temporal")(clip, np.zeros((3, 32, 48), bool))
    assert (out == rgb).all()


def _hands(T: int, z: float | None) -> HandTrack:
    kp3 = np.zeros((T, 21, 3), np.float32)
    valid = np.zeros(T, bool)
    if z is not None:
        kp3[1:, :, 2] = z
        kp3[1:, 4, 2] = z + 0.05
        valid[1:] = True
    return HandTrack(np.zeros((T, 21, 2), np.float32), kp3, valid, np.tile(np.eye(4), (T, 1, 1)), "right", valid.astype(np.float32))


def test_no_depth_keeps_the_robot_in_front():
    clip = ClipFrames("c", np.zeros((4, 30, 40, 3), np.uint8), np.eye(3), 30.0)
    est = load_backend("depth", "none")(clip, _hands(4, None))
    assert est.depth_m.shape == (4, 30, 40) and est.depth_m.dtype == np.float32
    assert np.isposinf(est.depth_m).all() and est.scene_occlusion is False


def test_hand_anchored_depth_lies_behind_the_hand():
    clip = ClipFrames("c", np.zeros((4, 30, 40, 3), np.uint8), np.eye(3), 30.0)
    est = load_backend("depth", "hand-anchored", margin_m=0.1)(clip, _hands(4, 0.5))
    assert est.scene_occlusion is True and est.depth_m.shape == (4, 30, 40)
    np.testing.assert_allclose(est.depth_m, 0.65, atol=1e-6)  # farthest keypoint 0.55 + 0.1, frame 0 held
    empty = load_backend("depth", "hand-anchored", default_m=0.8)(clip, _hands(4, None))
    np.testing.assert_allclose(empty.depth_m, 0.8)


EMBEDDED = [("hands", "mediapipe"), ("segment", "grabcut"), ("depth", "none"), ("depth", "hand-anchored"), ("inpaint", "opencv"), ("inpaint", "temporal")]


@pytest.mark.parametrize("stage,name", EMBEDDED)
def test_every_embedded_backend_is_registered_and_builds_without_settings(stage, name):
    # the embedded CPU defaults need no weights or paths: they build from their defaults
    assert name in backend_names(stage)
    assert callable(load_backend(stage, name))
