"""The camera wearer's hands point up or sideways: a "hand" hanging down is dropped."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.models.hands.lifting import finger_angle_deg
from embodiswap.models.hands.mediapipe import DEFAULT_MODEL_PATH, MediaPipeHands
from embodiswap.models.protocols import ClipFrames
from embodiswap.storage.video import pinhole_from_fov, read_video

needs_model = pytest.mark.skipif(
    not DEFAULT_MODEL_PATH.is_file(), reason=f"{DEFAULT_MODEL_PATH} missing: run `make mediapipe-model`"
)


def _hand(direction: tuple[float, float]) -> np.ndarray:
    """21 keypoints with the wrist at (100, 100) and the middle knuckle 30 px along `direction`."""
    uv = np.full((21, 2), 100.0)
    uv[9] = uv[0] + 30.0 * np.asarray(direction) / np.linalg.norm(direction)
    return uv


def test_finger_angle_is_measured_from_the_images_up():
    assert finger_angle_deg(_hand((0, -1))) == pytest.approx(0.0)  # image y grows downwards
    assert finger_angle_deg(_hand((1, 0))) == pytest.approx(90.0)
    assert finger_angle_deg(_hand((-1, 0))) == pytest.approx(90.0)  # left or right alike
    assert finger_angle_deg(_hand((1, 1))) == pytest.approx(135.0)
    assert finger_angle_deg(_hand((0, 1))) == pytest.approx(180.0)


@needs_model
def test_a_hand_hanging_down_is_not_the_wearers(shared_data):
    """The real photo's right hand (fingers up) upside down: the detector still finds it, with its
    fingers pointing down, and the backend drops its track unless told to keep every track."""
    rgb, fps = read_video(shared_data / "images" / "wilor_ego_kitchen.jpg")
    upright = ClipFrames("photo", rgb, pinhole_from_fov(480, 360, 80.0), fps)
    upside_down = ClipFrames("photo", np.ascontiguousarray(rgb[:, ::-1, ::-1]), pinhole_from_fov(480, 360, 80.0), fps)
    (det,) = MediaPipeHands().detect(upright)[0]
    assert finger_angle_deg(det.uv) < 45
    (flipped,) = MediaPipeHands(crop_tiles=()).detect(upside_down)[0]
    assert finger_angle_deg(flipped.uv) > 135
    assert MediaPipeHands()(upright).valid.all()
    assert not MediaPipeHands()(upside_down).valid.any()
    assert MediaPipeHands(max_finger_angle_deg=180)(upside_down).valid.all()


def test_the_angle_limit_is_checked():
    from embodiswap.models.segmentation.grabcut import GrabCutMask

    for bad in (0, -10, 181):
        with pytest.raises(ValueError, match="max_finger_angle_deg"):
            MediaPipeHands(max_finger_angle_deg=bad)
        with pytest.raises(ValueError, match="max_finger_angle_deg"):
            GrabCutMask(max_finger_angle_deg=bad)
