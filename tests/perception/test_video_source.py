"""storage.video: decoding real clips, image folders, intrinsics files, and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.storage.video import (
    SourceError,
    parse_frames,
    parse_size,
    pinhole_from_fov,
    read_intrinsics,
    read_video,
    scale_intrinsics,
    write_video,
)


@pytest.fixture(scope="module")
def kitchen_video(shared_data):
    return shared_data / "video" / "hawor_kitchen_plate.mp4"


def test_decodes_frames_of_the_real_clip(kitchen_video):
    rgb, fps = read_video(kitchen_video, parse_frames("10:30:4"), (480, 270))
    assert rgb.shape == (5, 270, 480, 3) and rgb.dtype == np.uint8
    assert fps == pytest.approx(30.0 / 4)
    assert rgb.std() > 10  # real content, not a black frame


def test_decodes_every_frame_at_source_size(kitchen_video):
    rgb, fps = read_video(kitchen_video, parse_frames("115:"))
    assert rgb.shape == (6, 1080, 1920, 3)  # 121 frames: 115..120
    assert fps == pytest.approx(30.0)


def test_truncated_real_video_fails_clearly(kitchen_video, tmp_path):
    data = kitchen_video.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(SourceError) as err:
        read_video(cut)
    msg = str(err.value)
    assert str(cut) in msg and "truncated" in msg and "Fix:" in msg


def test_truncated_faststart_video_reports_frames_and_allows_a_prefix(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (40, 64, 96, 3), dtype=np.uint8)
    path = write_video(tmp_path / "clip.mp4", frames, 25.0)
    data = path.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceError, match=r"header says 40 frames but only \d+ decode"):
        read_video(cut)
    head, _ = read_video(cut, parse_frames("0:5"))
    assert head.shape[0] == 5


def test_write_video_round_trip(tmp_path):
    x = np.linspace(0, 255, 81).astype(np.uint8)
    frames = np.stack([np.broadcast_to(np.roll(x, 3 * t)[None, :, None], (61, 81, 3)) for t in range(10)])
    path = write_video(tmp_path / "odd.mp4", frames, 10.0)  # odd size: padded to 82x62
    back, fps = read_video(path)
    assert back.shape == (10, 62, 82, 3) and fps == pytest.approx(10.0)
    assert np.abs(back[:, :61, :81].astype(int) - frames).mean() < 4


def test_missing_file_and_empty_folder(tmp_path):
    with pytest.raises(SourceError, match="does not exist"):
        read_video(tmp_path / "nope.mp4")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SourceError, match="no images"):
        read_video(tmp_path / "empty")
    (tmp_path / "bad.mp4").write_bytes(b"not a video at all")
    with pytest.raises(SourceError, match="cannot be opened"):
        read_video(tmp_path / "bad.mp4")


def test_photo_and_image_folder_are_clips(shared_data):
    photo, _ = read_video(shared_data / "images" / "wilor_ego_kitchen.jpg")
    assert photo.shape == (1, 360, 480, 3)
    folder, fps = read_video(shared_data / "images" / "epic_P28_101", size=(228, 128), folder_fps=60.0)
    assert folder.shape == (8, 128, 228, 3) and fps == 60.0
    every_other, fps2 = read_video(shared_data / "images" / "epic_P28_101", parse_frames("::2"), folder_fps=60.0)
    assert every_other.shape == (4, 256, 456, 3) and fps2 == 30.0


def test_reads_both_intrinsics_files(shared_data):
    cam = shared_data / "camera"
    K = read_intrinsics(cam / "hd1080_intrinsics.json", width=1920, height=1080)
    assert K[0, 0] == pytest.approx(1057.7323, abs=1e-3) and K[0, 2] == pytest.approx(972.515, abs=1e-3)
    K = read_intrinsics(cam / "epic_456x256_intrinsics.json", width=456, height=256)
    assert K[0, 0] == pytest.approx(248.789, abs=1e-3) and (K[0, 2], K[1, 2]) == (228, 128)
    # resized frames: the caller says what size the file was calibrated at
    K4 = read_intrinsics(cam / "hd1080_intrinsics.json", width=480, height=270, source_size=(1920, 1080))
    assert K4[0, 0] == pytest.approx(1057.7323 / 4, abs=1e-3)
    assert K4[1, 2] == pytest.approx((552.568 + 0.5) / 4 - 0.5, abs=1e-3)


def test_intrinsics_that_do_not_fit_fail_clearly(shared_data, tmp_path):
    cam = shared_data / "camera"
    with pytest.raises(SourceError, match="another resolution"):
        read_intrinsics(cam / "epic_456x256_intrinsics.json", width=1920, height=1080)
    with pytest.raises(SourceError, match="outside"):
        read_intrinsics(cam / "hd1080_intrinsics.json", width=480, height=270)
    with pytest.raises(SourceError, match="aspect ratio"):
        read_intrinsics(cam / "hd1080_intrinsics.json", width=640, height=480, source_size=(1920, 1080))
    bad = tmp_path / "k.json"
    bad.write_text('{"focal": 3}')
    with pytest.raises(SourceError, match="no camera matrix"):
        read_intrinsics(bad, width=640, height=480)
    with pytest.raises(SourceError, match="does not exist"):
        read_intrinsics(tmp_path / "none.json", width=640, height=480)
    with pytest.raises(SourceError, match="--fov-deg"):
        read_intrinsics(None, width=640, height=480)


def test_intrinsics_with_size_and_K_matrix(tmp_path):
    f = tmp_path / "k.json"
    f.write_text('{"K": [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]], "width": 640, "height": 480}')
    K = read_intrinsics(f, width=320, height=240)
    assert K[0, 0] == pytest.approx(250) and K[0, 2] == pytest.approx(159.5)


def test_pinhole_from_fov_and_scaling():
    K = pinhole_from_fov(640, 480, 90.0)
    assert K[0, 0] == pytest.approx(320.0) and K[0, 2] == pytest.approx(319.5)
    back = scale_intrinsics(scale_intrinsics(K, (640, 480), (320, 240)), (320, 240), (640, 480))
    np.testing.assert_allclose(back, K)
    # a pixel centre maps to the same ray after resizing
    half = scale_intrinsics(K, (640, 480), (320, 240))
    assert half[0, 2] == pytest.approx(159.5)


def test_spec_parsers():
    assert parse_frames("0:30") == slice(0, 30)
    assert parse_frames("10::3") == slice(10, None, 3)
    assert parse_frames(None) is None and parse_frames("") is None
    assert parse_size("640x480") == (640, 480)
    for bad in ("5", "a:b", "0:10:0", "-5:10"):
        with pytest.raises(SourceError):
            parse_frames(bad)
    with pytest.raises(SourceError):
        parse_size("640")


def _phone_video(path, upright_frames, rotation):
    """Frames stored turned, with the display matrix that shows them upright, as phones write portrait video."""
    import av

    k = {90: -1, -90: 1, 180: 2}[rotation]  # stored = upright turned against the display rotation
    stored = [np.ascontiguousarray(np.rot90(f, k)) for f in upright_frames]
    h, w = stored[0].shape[:2]
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=25)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.set_display_rotation(rotation)
        for f in stored:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


@pytest.mark.parametrize("rotation", [90, -90, 180])
def test_a_phone_video_is_read_upright(tmp_path, rotation):
    from embodiswap.storage.sources.video_source import probe_source
    from embodiswap.storage.video import read_frame_range

    frames = np.zeros((6, 48, 96, 3), np.uint8)
    frames[:, :16, :24] = 255  # a white block at the top left: which way up is plain to see
    path = _phone_video(tmp_path / "phone.mp4", frames, rotation)
    rgb, _ = read_video(path)
    assert rgb.shape == (6, 48, 96, 3)
    assert rgb[:, :12, :18].mean() > 200 and rgb[:, -12:, -18:].mean() < 50
    part = read_frame_range(path, 2, 5)
    assert part.rgb.shape == (3, 48, 96, 3) and part.source_size == (96, 48)
    assert probe_source(path)[:2] == (96, 48)  # width and height as shown
