"""Arrays written and read in pieces of frames (`Clip.array_writer`, `Clip.frames`) and video
frames decoded from a seek, streamed into `source/rgb` (issue 15)."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.storage import video as vio
from embodiswap.storage.dataset import Dataset, DatasetError, content_hash
from embodiswap.storage.sources import video_source

H, W = 48, 64  # the storage tests' clip size (conftest.py)


def pieces(a: np.ndarray, n: int):
    return [a[i : i + n] for i in range(0, len(a), n)]


@pytest.mark.parametrize("codec", ["jpeg:90", "zstd"])
def test_piecewise_write_equals_a_whole_write(tmp_path, codec, make_attrs, make_arrays, make_rgb):
    """Same bytes on disk, chunks, codec and sha256 as write_array, whatever the pieces: a JPEG
    chunk of several frames is encoded once, never decoded and re-encoded."""
    T = 13
    ds = Dataset.create(tmp_path / "d.zarr", image_codec=codec)
    clip = ds.create_clip("c0", make_attrs(T))
    rgb = make_rgb(T)
    arrays = {**make_arrays(T), "source/rgb": rgb}
    for name, data in arrays.items():
        if name == "annotations/target_point":
            continue
        whole = clip.write_array(f"{name}", data, chunk_frames=5)
        first = clip.read_array(name)
        for n in (1, 3, 7):
            with clip.array_writer(name, data.shape, data.dtype, chunk_frames=5) as w:
                for p in pieces(data, n):
                    w.append(p)
            assert w.ref == {**whole, "sha256": content_hash([data])} == whole
            again = clip.read_array(name)
            assert again.tobytes() == first.tobytes(), (name, n)


def test_writer_keeps_the_old_array_on_failure_and_checks_every_piece(tmp_path, make_attrs, make_arrays):
    T = 6
    clip = Dataset.create(tmp_path / "d.zarr").create_clip("c0", make_attrs(T))
    depth = make_arrays(T)["annotations/depth"]
    clip.write_array("annotations/depth", depth)
    with pytest.raises(RuntimeError, match="boom"):
        with clip.array_writer("annotations/depth", depth.shape, np.float32) as w:
            w.append(depth[:3] + 1)
            raise RuntimeError("boom")
    assert np.array_equal(clip.read_array("annotations/depth"), depth)
    with pytest.raises(DatasetError, match="only 3 of 6 frames"):
        with clip.array_writer("annotations/depth", depth.shape, np.float32) as w:
            w.append(depth[:3])
    with pytest.raises(DatasetError, match=">= 0"):  # the family's value rule, per piece
        with clip.array_writer("annotations/depth", depth.shape, np.float32) as w:
            w.append(-depth[:2])
    with pytest.raises(DatasetError, match="T=6"):  # the declared shape against the clip
        clip.array_writer("annotations/depth", (5, H, W), np.float32)
    with pytest.raises(DatasetError, match="does not fit"):
        with clip.array_writer("annotations/depth", depth.shape, np.float32) as w:
            w.append(depth[:2].astype(np.float64))
    assert np.array_equal(clip.read_array("annotations/depth"), depth)
    assert not [p for p in (clip.dataset.path / "clips/c0/annotations").iterdir() if p.name.startswith(".")]


def test_frame_reader_reads_frames_lazily(tmp_path, make_attrs, make_rgb):
    T = 9
    clip = Dataset.create(tmp_path / "d.zarr").create_clip("c0", make_attrs(T))
    rgb = make_rgb(T)
    clip.write_array("source/rgb", rgb, codec="zstd", chunk_frames=4)
    r = clip.frames("source/rgb")
    assert r.shape == rgb.shape and len(r) == T and r.ndim == 4 and r.dtype == np.uint8
    assert all(np.array_equal(r[t], rgb[t]) for t in range(T))
    assert np.array_equal(r[-1], rgb[-1]) and np.array_equal(r[2:7], rgb[2:7]) and np.array_equal(r[3, 5], rgb[3, 5])
    assert np.array_equal(np.stack(list(r)), rgb) and np.array_equal(np.asarray(r), rgb)
    with pytest.raises(IndexError):
        r[T]
    assert np.array_equal(r.copy(), rgb) and r.any() and r.astype(np.int16).dtype == np.int16  # other methods: the whole array


def test_video_frames_from_a_seek_are_the_frames_decoded_from_the_start(tmp_path, make_rgb):
    frames = make_rgb(40)
    path = vio.write_video(tmp_path / "clip.mp4", np.repeat(np.repeat(frames, 2, axis=1), 2, axis=2), 25.0)
    everything, fps = vio.read_video(path)
    for sl in (slice(17, 31), slice(5, 40, 3), slice(0, 9)):
        got, fps_sl = vio.read_video(path, sl)
        assert np.array_equal(got, everything[sl]) and fps_sl == pytest.approx(fps / (sl.step or 1))
    ranged = vio.read_frame_range(path, 21, 33)
    assert np.array_equal(ranged.rgb, everything[21:33])  # (one keyframe here: the seek lands on frame 0)


@pytest.mark.parametrize("chunk", [1, 4, 64])
def test_video_clip_streams_into_source_rgb(tmp_path, chunk, make_rgb):
    frames = make_rgb(20)
    path = vio.write_video(tmp_path / "clip.mp4", frames, 25.0)
    entry = video_source.clip_entry(str(path), intrinsics=None, fov_deg=70.0, frames="3:17", size=(32, 24), action="open", hand="right")
    ds = Dataset.create(tmp_path / f"d{chunk}.zarr")
    clip = ds.create_clip(entry["clip_id"], entry["attrs"])
    video_source.write_clip_arrays(clip, entry["source"], chunk_frames=chunk)
    want, _ = vio.read_video(path, slice(3, 17), (32, 24))
    assert np.array_equal(clip.read_array("source/rgb"), clip.frames("source/rgb")[:])
    assert clip.info.num_frames == 14 and clip.info.size == (32, 24)
    # the same JPEG bytes as a whole write of the frames read_video returns
    whole = Dataset.create(tmp_path / f"w{chunk}.zarr").create_clip(entry["clip_id"], entry["attrs"])
    whole.update_attrs(size=[32, 24])
    whole.write_array("source/rgb", want)
    assert clip.read_array("source/rgb").tobytes() == whole.read_array("source/rgb").tobytes()


def test_a_probe_count_that_differs_from_the_decoded_count_follows_the_frames(tmp_path, make_rgb):
    frames = make_rgb(12)
    path = vio.write_video(tmp_path / "clip.mp4", frames, 25.0)
    entry = video_source.clip_entry(str(path), intrinsics=None, fov_deg=70.0, frames=None, size=None, action="open", hand="right")
    entry["attrs"]["num_frames"] = 15  # a header that promises more frames than decode
    clip = Dataset.create(tmp_path / "d.zarr").create_clip(entry["clip_id"], entry["attrs"])
    video_source.write_clip_arrays(clip, entry["source"], chunk_frames=4)
    assert clip.info.num_frames == 12 and clip.read_array("source/rgb").shape[0] == 12
