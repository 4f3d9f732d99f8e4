"""The MediaPipe hand backend on real images, its metric lift, handedness and tracking."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.models.hands.lifting import Detection, associate, chirality, dorsal_cue, hand_size_px, lift_to_camera, project, side_cue
from embodiswap.models.hands.mediapipe import DEFAULT_MODEL_PATH, MediaPipeHands, MissingModelError, track_hands
from embodiswap.models.protocols import ClipFrames
from embodiswap.models.registry import load_backend
from embodiswap.storage.video import pinhole_from_fov, read_intrinsics, read_video
from perception_scenes import right_hand_shape

needs_model = pytest.mark.skipif(
    not DEFAULT_MODEL_PATH.is_file(), reason=f"{DEFAULT_MODEL_PATH} missing: run `make mediapipe-model`"
)

@pytest.fixture(scope="module")
def photo(shared_data):
    rgb, fps = read_video(shared_data / "images" / "wilor_ego_kitchen.jpg")
    return ClipFrames("photo", rgb, pinhole_from_fov(480, 360, 80.0), fps)


@pytest.fixture(scope="module")
def backend():
    return MediaPipeHands()


@needs_model
def test_finds_the_hand_in_the_real_photo(photo, backend):
    track = backend(photo)
    assert track.valid.tolist() == [True]
    uv = track.keypoints_2d[0]
    assert (uv[:, 0] > 0).all() and (uv[:, 0] < 480).all() and (uv[:, 1] > 0).all() and (uv[:, 1] < 360).all()
    # the clearly visible hand is the right one holding the tongs, right of centre
    assert uv[:, 0].mean() > 240 and track.hand == "right"
    z = track.keypoints_3d[0, :, 2]
    assert 0.1 < np.median(z) < 1.5  # an arm's length, in metres
    np.testing.assert_allclose(project(track.keypoints_3d[0].astype(float), photo.K), uv, atol=0.05)
    assert track.camera_pose.shape == (1, 4, 4) and 0 < track.confidence[0] <= 1


@needs_model
def test_lifted_fit_reprojects_onto_the_detections(photo, backend):
    (det,) = backend.detect(photo)[0]
    import mediapipe  # noqa: F401  (the backend above already needed it)

    # the fit itself, before snapping to the rays, lands near the 2D keypoints
    world = det.xyz - det.xyz.mean(0)  # any rigid copy of the shape will do
    lift = lift_to_camera(det.uv, world, photo.K, snap_to_2d=False)
    hand_px = np.linalg.norm(det.uv[9] - det.uv[0])
    assert lift.reprojection_px < 0.25 * hand_px
    assert (lift.keypoints_3d[:, 2] > 0).all()


@needs_model
def test_handedness_flips_on_the_mirrored_photo(photo, backend):
    mirrored = ClipFrames("mirror", np.ascontiguousarray(photo.rgb[:, :, ::-1]), photo.K, photo.fps)
    a, b = backend(photo), backend(mirrored)
    assert a.valid[0] and b.valid[0]
    assert {a.hand, b.hand} == {"left", "right"}
    # the same hand, mirrored (the detector itself is not exactly mirror-symmetric)
    np.testing.assert_allclose(b.keypoints_2d[0, :, 0].mean(), 479 - a.keypoints_2d[0, :, 0].mean(), atol=30)


@needs_model
def test_tracks_hands_in_the_real_video(shared_data):
    rgb, fps = read_video(shared_data / "video" / "hawor_kitchen_plate.mp4", slice(0, 24, 2), (480, 270))
    K = read_intrinsics(shared_data / "camera" / "hd1080_intrinsics.json", width=480, height=270, source_size=(1920, 1080))
    track = load_backend("hands", "mediapipe")(ClipFrames("kitchen", rgb, K, fps))
    assert track.keypoints_2d.shape == (12, 21, 2) and track.keypoints_3d.shape == (12, 21, 3)
    assert track.valid.mean() >= 0.5
    assert track.hand in ("left", "right")
    z = track.keypoints_3d[track.valid][..., 2]
    assert np.isfinite(z).all() and 0.1 < np.median(z) < 2.0
    assert (track.keypoints_2d[~track.valid] == 0).all()


def test_missing_bundle_says_how_to_build_it(tmp_path, photo):
    backend = MediaPipeHands(model_path=tmp_path / "absent.task")
    with pytest.raises(MissingModelError, match="make mediapipe-model"):
        backend(photo)


def test_lift_recovers_a_known_translation():
    K = pinhole_from_fov(640, 480, 70.0)
    shape = right_hand_shape()
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    t = np.array([0.08, 0.05, 0.45])
    uv = project(shape @ R.T + t, K)
    lift = lift_to_camera(uv, shape, K, snap_to_2d=False)
    assert lift.reprojection_px < 0.05
    np.testing.assert_allclose(lift.keypoints_3d, shape @ R.T + t, atol=1e-3)
    snapped = lift_to_camera(uv + 1.0, shape, K)  # noisy 2D: snapped keypoints sit on their rays
    np.testing.assert_allclose(project(snapped.keypoints_3d, K), uv + 1.0, atol=1e-6)


def test_chirality_and_side_flip_under_mirroring():
    right = right_hand_shape()
    left = right * np.array([-1.0, 1.0, 1.0])
    assert chirality(right) > 0.05 and chirality(left) < -0.05
    # rotation does not change it
    c, s = np.cos(2.0), np.sin(2.0)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    assert chirality(right @ R.T) > 0.05
    uv = np.zeros((21, 2))
    uv[0], uv[9] = (500, 450), (420, 300)  # forearm from the bottom right
    assert side_cue(uv, 640) > 0.3
    uv[:, 0] = 639 - uv[:, 0]
    assert side_cue(uv, 640) < -0.3
    # seen from the back (palm away, +z), the right hand's 2D layout says right, rotated or not
    K = pinhole_from_fov(640, 480, 70.0)
    for R in (np.eye(3), np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])):
        uv = project(right @ R.T + [0, 0, 0.4], K)
        assert dorsal_cue(uv) > 0.8
        uv[:, 0] = 639 - uv[:, 0]
        assert dorsal_cue(uv) < -0.8


def _det(frame: int, x: float, side: float, z: float = 0.5, size: float = 50.0) -> Detection:
    uv = np.tile([[x, 200.0]], (21, 1)) + np.random.default_rng(frame).normal(0, 0.5, (21, 2))
    uv[9] = (x, 200.0 - size)
    xyz = np.column_stack([uv, np.full(21, z)])
    return Detection(frame, uv, xyz, 0.9, 0.0, side)


def test_tracking_labels_two_hands_fills_gaps_and_picks_the_dominant_one():
    K = pinhole_from_fov(640, 480, 70.0)
    T = 12
    per_frame = []
    for t in range(T):
        dets = [_det(t, 450 + 2 * t, side=0.5)]  # right hand, every frame but two
        if t in (5, 6):
            dets = []
        if t < 4:
            dets.append(_det(t, 150.0, side=-0.5))  # left hand, first frames only
        per_frame.append(dets)
    # the keypoints here are blobs, not hands (no orientation): the orientation check is off
    track = track_hands(per_frame, num_frames=T, width=640, K=K, fill_gap_frames=3, smooth_sigma_frames=0, orientation_flip_deg=0)
    assert track.hand == "right"
    assert track.valid.all()  # the 2-frame gap is filled
    assert track.confidence[5] == pytest.approx(0.45) and track.confidence[4] == pytest.approx(0.9)
    assert track.keypoints_2d[5, 0, 0] == pytest.approx((2 * track.keypoints_2d[4, 0, 0] + track.keypoints_2d[7, 0, 0]) / 3, abs=0.01)
    left = track_hands(per_frame, num_frames=T, width=640, K=K, hand="left", orientation_flip_deg=0)
    assert left.valid[:4].all() and not left.valid[4:].any()
    assert (left.keypoints_2d[:4, :, 0] < 200).all()
    none = track_hands(per_frame, num_frames=T, width=640, K=K, fill_gap_frames=1, smooth_sigma_frames=0, orientation_flip_deg=0)
    assert not none.valid[5] and not none.valid[6]


def test_a_known_acting_hand_takes_a_weakly_labelled_track():
    """The source says the right hand acts; its one track's cues lean weakly left (a fist seen
    from behind in the middle of the image): the track is the right hand's. Strong cues for the
    left hand keep it the left hand's, and with the hand unknown the cues decide."""
    K = pinhole_from_fov(640, 480, 70.0)
    weak = [[_det(t, 330.0 + t, side=-0.1)] for t in range(8)]
    strong = [[_det(t, 330.0 + t, side=-0.6)] for t in range(8)]
    kw = dict(num_frames=8, width=640, K=K, smooth_sigma_frames=0, orientation_flip_deg=0)
    assert track_hands(weak, hand="right", **kw).valid.all()
    assert not track_hands(strong, hand="right", **kw).valid.any()
    auto = track_hands(weak, hand="auto", **kw)
    assert auto.hand == "left" and auto.valid.all()


def test_short_false_detections_are_dropped():
    K = pinhole_from_fov(640, 480, 70.0)
    per_frame = [[_det(t, 450.0, 0.5)] for t in range(8)]
    per_frame[3].append(_det(3, 100.0, -0.5))  # a one-frame blip on the other side
    track = track_hands(per_frame, num_frames=8, width=640, K=K, hand="left")
    assert not track.valid.any()



def test_a_misfit_of_another_size_does_not_join_a_track():
    """A detector's small "hand" on an object beside a tracked hand starts a track of its own, so
    the real hand, found again a frame later, keeps its track; a hand that grows as it comes
    nearer stays in its track."""
    per_frame = [[_det(t, 300.0 + 3 * t, 0.5)] for t in range(9)]
    per_frame[4] = [_det(4, 330.0, 0.5, size=12.0)]  # the real hand missed, a misfit nearby
    for t in range(5, 9):
        per_frame[t] = [_det(t, 300.0 + 3 * t, 0.5, size=50.0 * 1.12 ** (t - 4))]  # coming nearer
    assert hand_size_px(per_frame[8][0].uv) == pytest.approx(50 * 1.12**4, abs=2)
    tracks = associate(per_frame, 640)
    main = next(tr for tr in tracks if tr.detections[0].frame == 0)
    assert [d.frame for d in main.detections] == [0, 1, 2, 3, 5, 6, 7, 8]
    assert any([d.frame for d in tr.detections] == [4] for tr in tracks)
    # without the size check the misfit takes the real hand's place (the old behaviour)
    loose = next(tr for tr in associate(per_frame, 640, max_size_ratio=np.inf) if tr.detections[0].frame == 0)
    assert 4 in [d.frame for d in loose.detections]


def test_tracking_means_the_same_times_at_60_fps():
    """A clip at 60 fps with every frame twice is tracked as the 30 fps clip: gaps filled and
    smoothing over the same times (frame counts are at 30 fps, scaled to the clip's rate)."""
    from dataclasses import replace

    K = pinhole_from_fov(640, 480, 70.0)
    T = 16
    per30 = [[_det(t, 300.0 + 6 * t + 3 * np.sin(t), 0.5)] for t in range(T)]
    for t in (6, 7, 8):
        per30[t] = []  # a 3-frame gap: filled at 30 fps (fill_gap_frames=3)
    per60 = [[replace(d, frame=2 * t + k) for d in per30[t]] for t in range(T) for k in (0, 1)]
    kw = dict(width=640, K=K, orientation_flip_deg=0)
    a = track_hands(per30, num_frames=T, fps=30.0, **kw)
    b = track_hands(per60, num_frames=2 * T, fps=60.0, **kw)
    assert a.valid.all() and b.valid.all()  # the 6-frame gap at 60 fps is the same 0.2 s
    # within the half frame the doubled frames lag (the hand moves 6 px a frame)
    np.testing.assert_allclose(b.keypoints_2d[::2, :, 0], a.keypoints_2d[:, :, 0], atol=3.0)


_NATIVE = b"W0000 00:00:1797750570.645188    1010 inference_runner_litert.cc:1433] Input tensor memory is not aligned\n"


class _LateWarningLandmarker:
    """Stands in for MediaPipe's landmarker: no hands, and a native warning (written to fd 2 as C
    code does) on the third frame only, as LiteRT prints on the first misaligned input it meets."""

    def __init__(self):
        self.t = 0

    def detect(self, image):
        import os
        from types import SimpleNamespace

        if self.t == 2:
            os.write(2, _NATIVE)
        self.t += 1
        return SimpleNamespace(hand_landmarks=[], hand_world_landmarks=[], handedness=[])

    def close(self):
        pass


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("verbose", ["", "1"])
def test_a_native_warning_on_a_later_frame_stays_hidden(monkeypatch, capfd, verbose, workers):
    pytest.importorskip("mediapipe")
    monkeypatch.setenv("EMBODISWAP_VERBOSE", verbose)
    backend = MediaPipeHands(video_mode=False, workers=workers)
    monkeypatch.setattr(backend, "_landmarker", _LateWarningLandmarker)
    frames = np.zeros((8, 48, 64, 3), np.uint8)  # with two landmarkers one of them sees a third frame
    assert backend.detect(ClipFrames("c", frames, pinhole_from_fov(64, 48, 60.0), 30.0)) == [[]] * 8
    err = capfd.readouterr().err
    assert ("inference_runner_litert.cc" in err) == bool(verbose)  # shown with --verbose only


def test_hiding_native_logs_keeps_every_other_line(monkeypatch, capfd):
    import os
    import threading

    from embodiswap.models.hands.mediapipe import native_logs_hidden

    monkeypatch.delenv("EMBODISWAP_VERBOSE", raising=False)
    with native_logs_hidden():
        os.write(2, b"INFO: [environment.cc:12] ...\n")
        os.write(2, b"INFO: Created TensorFlow Lite XNNPACK delegate for CPU.\n")
        os.write(2, b"WARNING: Read-only tensor #3 (model_1/model/up_sampling2d_1/mul) has an unaligned buffer\n")
        os.write(2, _NATIVE)
        other = threading.Thread(target=lambda: os.write(2, b"clip c: step ingest failed, see above\n"))
        other.start()
        other.join()
        os.write(1, b"12/52 steps\r")
    out, err = capfd.readouterr()
    assert err == "clip c: step ingest failed, see above\n"  # another thread's message is delayed, not lost
    assert out == "12/52 steps\r"  # on the descriptor it was printed to, partial line included


def _in_two_threads(a, b) -> None:
    """Run a and b in two threads and wait for both (their events order their blocks)."""
    import threading

    threads = [threading.Thread(target=a), threading.Thread(target=b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)


def test_quiet_blocks_in_two_threads_at_once_leave_stdout_working(capfd):
    # block A opens, block B opens, A closes, B closes: with a redirection per block, B put A's
    # sink back as stdout and everything printed afterwards was lost (a run's --json summary)
    import os
    import threading

    from embodiswap.robots._pybullet import quiet_fds

    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()

    def block_a():
        with quiet_fds():
            os.write(1, b"native A\n")
            a_in.set()
            b_in.wait(10)
        a_out.set()

    def block_b():
        a_in.wait(10)
        with quiet_fds(keep=lambda line: line.startswith("ours")):
            b_in.set()
            a_out.wait(10)
            os.write(1, b"native B\nours: kept\n")

    _in_two_threads(block_a, block_b)
    os.write(1, b"after both\n")
    out = capfd.readouterr().out
    assert "after both" in out and "ours: kept" in out
    assert "native A" not in out and "native B" not in out


def test_a_native_line_half_written_when_another_block_ends_stays_hidden(capfd, monkeypatch):
    # two landmarkers in two threads: TFLite writes "INFO: " and the rest of its line apart, and
    # block A ending between the two writes of block B's thread saw "INFO: " alone and then the
    # rest as a line of its own, which is not MediaPipe's form: it reached the terminal (this rest
    # has no "[file.cc:N]" for the pattern to know it by; only waiting for the line's end hides it)
    import os
    import threading

    from embodiswap.models.hands.mediapipe import native_logs_hidden

    monkeypatch.delenv("EMBODISWAP_VERBOSE", raising=False)
    a_in, half, a_out = threading.Event(), threading.Event(), threading.Event()

    def block_a():
        with native_logs_hidden():
            a_in.set()
            half.wait(10)
        a_out.set()

    def block_b():
        a_in.wait(10)
        with native_logs_hidden():
            os.write(2, b"INFO: ")
            half.set()
            a_out.wait(10)
            os.write(2, b"Created TensorFlow Lite XNNPACK delegate for CPU.\n")

    _in_two_threads(block_a, block_b)
    assert capfd.readouterr().err == ""


def test_pybullets_warning_without_a_newline_stays_hidden_beside_a_native_block(capfd, monkeypatch):
    # PyBullet ends each warning with the link's name and no newline ("...:\ntcp"); when the
    # landmarker's block (which keeps every line not MediaPipe's) outlived PyBullet's, a run's log
    # showed "tcptcp"
    import os
    import threading

    from embodiswap.models.hands.mediapipe import native_logs_hidden
    from embodiswap.robots._pybullet import quiet_fds

    monkeypatch.delenv("EMBODISWAP_VERBOSE", raising=False)
    a_in, b_out = threading.Event(), threading.Event()

    def landmarker():
        with native_logs_hidden():
            a_in.set()
            b_out.wait(10)
            os.write(2, b"clip c: a message of ours\n")

    def pybullet():
        a_in.wait(10)
        with quiet_fds():
            os.write(1, b"b3Warning[BulletUrdfImporter.cpp,126]:\ntcp")
        b_out.set()

    _in_two_threads(landmarker, pybullet)
    out, err = capfd.readouterr()
    assert out == "" and err == "clip c: a message of ours\n"


def test_pybullets_warnings_stay_hidden_when_a_native_block_ends_inside_pybullets(capfd, monkeypatch):
    # the landmarker's block (which keeps every line that is not MediaPipe's) ended while PyBullet's
    # block in another thread was open and had printed its per-link warnings: the first block out
    # handled all the bytes and kept PyBullet's lines (8 of them in a seed-5 synthetic run, when a
    # clip without a hand pose reached ik early). Bytes printed while a block that keeps nothing is
    # open are that block's to drop; what came before it is still the other block's to keep.
    import os
    import threading

    from embodiswap.models.hands.mediapipe import native_logs_hidden
    from embodiswap.robots._pybullet import quiet_fds

    monkeypatch.delenv("EMBODISWAP_VERBOSE", raising=False)
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()

    def landmarker():
        with native_logs_hidden():
            os.write(2, b"clip c: before pybullet\n")
            a_in.set()
            b_in.wait(10)
        a_out.set()

    def pybullet():
        a_in.wait(10)
        with quiet_fds():
            os.write(1, b"b3Warning[BulletUrdfImporter.cpp,126]:\nNo inertial data for link, using mass=1\n")
            b_in.set()
            a_out.wait(10)
            os.write(1, b"b3Warning[BulletUrdfImporter.cpp,126]:\ntcp")

    _in_two_threads(landmarker, pybullet)
    out, err = capfd.readouterr()
    assert out == "" and err == "clip c: before pybullet\n"
