"""Frames shared by threads (`models.threads`): GrabCut and the MediaPipe landmarker give the
same masks and detections on one thread or two, whatever ran before."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from test_grabcut import _track, drawn_clip

from embodiswap.models.hands.mediapipe import DEFAULT_MODEL_PATH, MediaPipeHands
from embodiswap.models.protocols import ClipFrames
from embodiswap.models.segmentation.grabcut import GrabCutMask
from embodiswap.models.threads import WORKERS_ENV, default_workers, thread_map
from embodiswap.storage.video import read_video


def test_thread_map_keeps_the_order_and_uses_the_threads():
    seen = set()

    def f(x):
        seen.add(threading.current_thread().name)
        return x * x

    assert thread_map(f, range(20), workers=2) == [x * x for x in range(20)]
    assert all(name.startswith("embodiswap-frames") for name in seen)
    seen.clear()
    assert thread_map(f, range(5), workers=1) == [0, 1, 4, 9, 16] and seen == {threading.current_thread().name}
    with pytest.raises(ZeroDivisionError):
        thread_map(lambda x: 1 // x, [1, 0, 2], workers=2)


def test_the_environment_sets_the_threads(monkeypatch):
    monkeypatch.setenv(WORKERS_ENV, "3")
    assert default_workers() == 3 and GrabCutMask().workers == 3 and MediaPipeHands().workers == 3
    monkeypatch.setenv(WORKERS_ENV, "none")
    with pytest.raises(ValueError, match=f"{WORKERS_ENV} must be a whole number of at least 1"):
        GrabCutMask()


def test_grabcut_masks_do_not_depend_on_threads_or_what_ran_before():
    clip, _, uv = drawn_clip(T=6)
    track = _track(uv, np.ones(6, bool))
    one = GrabCutMask(detector=None, workers=1).hand_masks(clip, track.keypoints_2d, track.valid, "right")
    two = GrabCutMask(detector=None, workers=2).hand_masks(clip, track.keypoints_2d, track.valid, "right")
    # the frames in another order, in a thread whose generator has drawn already
    g = GrabCutMask(detector=None, workers=1)
    g.frame_mask(clip.rgb[3], uv[3], "right")
    late = np.stack([g.frame_mask(clip.rgb[t], uv[t], "right") for t in reversed(range(6))])[::-1]
    np.testing.assert_array_equal(one, two)
    assert one.any()
    # hand_masks votes over time; frame_mask alone does not: compare the unvoted frames
    single = np.stack([GrabCutMask(detector=None, workers=1).frame_mask(clip.rgb[t], uv[t], "right") for t in range(6)])
    np.testing.assert_array_equal(single, late)
    with pytest.raises(ValueError, match="workers"):
        GrabCutMask(workers=0)


@pytest.mark.skipif(not DEFAULT_MODEL_PATH.is_file(), reason=f"{DEFAULT_MODEL_PATH} missing: run `make mediapipe-model`")
@pytest.mark.parametrize("video_mode", [False, True])
def test_detections_do_not_depend_on_the_landmarker_threads(shared_data, video_mode, capfd, monkeypatch):
    monkeypatch.delenv("EMBODISWAP_VERBOSE", raising=False)
    # the GIF (both hands, small ones at the border): the whole frame and the segment backend's
    # crops on each frame
    rgb, _ = read_video(shared_data / "video" / "lavila_ego4d_kitchen_container.gif", frames=slice(0, 6))
    H, W = rgb.shape[1:3]
    f = 0.5 * W / np.tan(np.deg2rad(50.0))
    clip = ClipFrames("gif", rgb, np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]]), 25.0)
    found = [MediaPipeHands(video_mode=video_mode, num_hands=4, crop_when="always", crop_one_per_hand=False,
                            crop_tiles=GrabCutMask().detect_tiles, workers=w).detect(clip) for w in (1, 2)]
    assert sum(map(len, found[0])) > 0

    def key(per_frame):
        return [[(d.frame, round(float(d.score), 9), d.uv.tobytes()) for d in ds] for ds in per_frame]

    assert key(found[0]) == key(found[1])
    # the landmarkers' start-up lines (made one after another, not in the threads) stay hidden
    err = capfd.readouterr().err
    assert ".cc:" not in err and "TensorFlow" not in err, err
    with pytest.raises(ValueError, match="workers"):
        MediaPipeHands(workers=0)


def test_temporal_inpainting_does_not_depend_on_threads():
    from perception_scenes import moving_blob_clip

    from embodiswap.models.inpainting.temporal import TemporalInpaint

    rgb, mask, _ = moving_blob_clip(frames=10, height=240, width=320, pan_px=1.5)
    clip = ClipFrames("blob", rgb, np.eye(3), 30.0)
    one, two = (TemporalInpaint(workers=w)(clip, mask) for w in (1, 2))
    np.testing.assert_array_equal(one, two)
    assert (one != rgb).any()
    # the fallback on threads too: a hole no frame sees
    still = np.broadcast_to(mask[3], mask.shape).copy()
    np.testing.assert_array_equal(TemporalInpaint(workers=1)(clip, still), TemporalInpaint(workers=2)(clip, still))
