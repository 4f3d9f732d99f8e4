"""On the real Ego4D spray clip the tracker's other hand is a red cloth beside the bottle: the
wearer-at-border rule finds that run is not the wearer's arm, and finds the wearer's right arm is."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.models.hands.mediapipe import DEFAULT_MODEL_PATH, MediaPipeHands
from embodiswap.models.protocols import ClipFrames
from embodiswap.models.segmentation.grabcut import GrabCutMask, reaches_border
from embodiswap.storage.video import pinhole_from_fov, read_video

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL_PATH.is_file(), reason=f"{DEFAULT_MODEL_PATH} missing: run `make mediapipe-model`")


def test_the_spray_clips_other_hand_is_a_cloth_and_its_right_arm_the_wearers(shared_data):
    rgb, fps = read_video(shared_data / "video" / "vitra_ego4d_spray_bottle.mp4")
    H, W = rgb.shape[1:3]
    clip = ClipFrames("spray", rgb, pinhole_from_fov(W, H, 70.0), fps)
    track = MediaPipeHands()(clip)
    assert track.hand == "right" and track.valid.mean() > 0.9
    other = np.asarray(track.other_valid, bool)
    assert other.sum() >= 8  # the cloth, tracked over several frames
    gc = GrabCutMask()
    flags = gc.not_wearer_frames(clip, track.other_keypoints_2d, other, "left")
    assert flags[other].all() and not flags[~other].any()
    assert not gc.not_wearer_frames(clip, track.keypoints_2d, track.valid, "right").any()


def test_the_kitchen_clips_left_hand_stays_the_wearers_where_grabcut_loses_its_forearm(shared_data):
    """Frames 80-120 of the kitchen clip: both hands hold the plate; in the last ten GrabCut loses
    the left forearm against the floor of its colour, yet the run reaches the border in most."""
    from embodiswap.storage.video import read_intrinsics

    rgb, fps = read_video(shared_data / "video" / "hawor_kitchen_plate.mp4", slice(80, 121), (640, 360))
    K = read_intrinsics(shared_data / "camera" / "hd1080_intrinsics.json", width=640, height=360, source_size=(1920, 1080))
    clip = ClipFrames("kitchen", rgb, K, fps)
    track = MediaPipeHands()(clip)
    other = np.asarray(track.other_valid, bool)
    assert other.sum() >= 20
    gc = GrabCutMask()
    last = np.flatnonzero(other)[-10:]
    reach = [reaches_border(gc.frame_mask(rgb[t], track.other_keypoints_2d[t], "left"), track.other_keypoints_2d[t]) for t in last]
    assert sum(reach) <= 7  # the forearm lost in some of them
    assert not gc.not_wearer_frames(clip, track.other_keypoints_2d, other, "left").any()
