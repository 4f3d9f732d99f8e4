"""Codec specs and the Zarr v3 per-frame image codec, over every registered codec."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import zarr

from embodiswap.storage.codecs import IMAGE_CODEC_NAME, ImageFramesCodec, codec_names, parse_codec
from embodiswap.storage.dataset import DamagedArrayError, Dataset, DatasetError

SPECS = [f"{name}:lossless" if name == "jpegxl" else name for name in codec_names()] + ["jpeg:75", "jpegxl:90"]


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def test_parse_codec_canonical_forms_and_errors():
    assert str(parse_codec("jpeg")) == "jpeg:90"
    assert str(parse_codec("JPEG:75")) == "jpeg:75"
    assert str(parse_codec("zstd")) == "zstd:3"
    assert str(parse_codec("avif")) == "avif:80"
    assert str(parse_codec("jpegxl:lossless")) == "jpegxl:lossless"
    assert str(parse_codec("png")) == "png"
    assert parse_codec("jpeg:90").lossy and not parse_codec("png").lossy and not parse_codec("jpegxl:lossless").lossy
    for bad, message in [("gif", "unknown codec 'gif'; known codecs: zstd"), ("jpeg:0", "outside 1-100"),
                         ("jpeg:high", "not an integer"), ("png:5", "lossless"), ("avif:lossless", "no lossless"),
                         ("zstd:10", "outside 1-9")]:
        with pytest.raises(ValueError, match=message):
            parse_codec(bad)
    for spec in SPECS:
        assert str(parse_codec(str(parse_codec(spec)))) == str(parse_codec(spec))


@pytest.mark.parametrize("spec", SPECS)
def test_every_codec_round_trips_image_frames(tmp_path, make_attrs, make_rgb, spec):
    frames = make_rgb(5)
    ds = Dataset.create(tmp_path / "d.zarr", image_codec=spec)
    clip = ds.create_clip("c0", make_attrs(num_frames=5))
    ref = clip.write_array("source/rgb", frames, chunk_frames=2)  # 3 chunks, the last one partial
    assert ref["codec"] == str(parse_codec(spec))
    back = clip.read_array("source/rgb")
    assert back.shape == frames.shape and back.dtype == np.uint8
    if parse_codec(spec).lossy:
        assert min(psnr(a, b) for a, b in zip(frames, back)) > 30
        assert not np.array_equal(back, frames)
    else:
        np.testing.assert_array_equal(back, frames)
    np.testing.assert_array_equal(clip.read_array("source/rgb", slice(3, 4)), back[3:4])


@pytest.mark.parametrize("spec", ["jpeg:90", "png", "jpegxl:lossless"])
@pytest.mark.parametrize("channels", [None, 1])
def test_image_codecs_take_gray_frames(tmp_path, make_attrs, make_rgb, spec, channels):
    gray = make_rgb(4)[..., 1]
    data = gray if channels is None else gray[..., None]
    clip = Dataset.create(tmp_path / "d.zarr").create_clip("c0", make_attrs(num_frames=4))
    clip.write_array("custom/gray", data, codec=spec)
    back = clip.read_array("custom/gray")
    assert back.shape == data.shape
    assert psnr(back, data) > 35


def test_image_codec_refuses_arrays_it_cannot_store(tmp_path, make_attrs):
    clip = Dataset.create(tmp_path / "d.zarr").create_clip("c0", make_attrs(num_frames=4))
    with pytest.raises(DatasetError, match="uint8 frames.*use codec='zstd'"):
        clip.write_array("custom/f", np.zeros((4, 8, 8, 3), np.float32), codec="jpeg")
    with pytest.raises(DatasetError, match=r"C in \(1, 3\)"):
        clip.write_array("custom/rgba", np.zeros((4, 8, 8, 4), np.uint8), codec="jpeg")
    clip.write_array("custom/rgba", np.full((4, 8, 8, 4), 7, np.uint8), codec="png")
    assert (clip.read_array("custom/rgba") == 7).all()
    with pytest.raises(ValueError, match="uint8"):
        zarr.create_array(zarr.storage.MemoryStore(), shape=(2, 4, 4), dtype="f4",
                          serializer=ImageFramesCodec(format="jpeg", level=90), compressors=None)


def test_codec_is_recorded_in_the_array_metadata_and_read_by_a_fresh_process(tmp_path, make_attrs, make_rgb):
    ds = Dataset.create(tmp_path / "d.zarr")
    clip = ds.create_clip("c0", make_attrs(num_frames=3))
    frames = make_rgb(3)
    clip.write_array("source/rgb", frames)
    meta = json.loads((tmp_path / "d.zarr/clips/c0/source/rgb/zarr.json").read_text())
    assert meta["codecs"] == [{"name": IMAGE_CODEC_NAME, "configuration": {"format": "jpeg", "level": 90}}, {"name": "crc32c"}]
    assert meta["dimension_names"] == ["T", "H", "W", None]
    code = (
        "import sys, numpy as np; from embodiswap.storage.dataset import Dataset; "
        "x = Dataset.open(sys.argv[1], mode='r').clip('c0').read_array('source/rgb'); "
        "print(x.shape, int(x.astype(np.int64).sum()))"
    )
    out = subprocess.run([sys.executable, "-c", code, str(ds.path)], capture_output=True, text=True, check=True)
    back = clip.read_array("source/rgb")
    assert out.stdout.strip() == f"{back.shape} {int(back.astype(np.int64).sum())}"


def test_damaged_chunk_gives_a_clear_error(tmp_path, make_attrs, make_rgb):
    clip = Dataset.create(tmp_path / "d.zarr").create_clip("c0", make_attrs(num_frames=2))
    clip.write_array("source/rgb", make_rgb(2), chunk_frames=2)
    (chunk,) = (tmp_path / "d.zarr/clips/c0/source/rgb").glob("c.*")
    chunk.write_bytes(b"garbage" + chunk.read_bytes())
    with pytest.raises(DamagedArrayError, match=r"clip 'c0': array 'source/rgb' is damaged: chunk c\.0\.0\.0\.0 .*--repair"):
        clip.read_array("source/rgb")


def test_zstd_shuffles_multi_byte_arrays_and_stays_lossless(tmp_path, make_attrs):
    clip = Dataset.create(tmp_path / "d.zarr").create_clip("c0", make_attrs(num_frames=4))
    # a tilted plane seen by a camera: smooth, but every float32 differs in its low bits
    y, x = np.mgrid[0:48, 0:64].astype(np.float32)
    depth = np.stack([1.0 / (0.01 * y + 0.003 * x + 0.5 + 0.01 * t) for t in range(4)]).astype(np.float32)
    clip.write_array("annotations/depth", depth)
    clip.write_array("annotations/mask", depth > 1.5)
    np.testing.assert_array_equal(clip.read_array("annotations/depth"), depth)
    blosc, crc = clip.array_info("annotations/depth")["codecs"][1:]
    assert crc["name"] == "crc32c"
    assert blosc["name"] == "blosc" and blosc["configuration"]["cname"] == "zstd"
    assert blosc["configuration"]["shuffle"] == "shuffle"
    assert [c["name"] for c in clip.array_info("annotations/mask")["codecs"]] == ["bytes", "zstd", "crc32c"]
    stored = sum(p.stat().st_size for p in (tmp_path / "d.zarr/clips/c0/annotations/depth").glob("c.*"))
    import numcodecs

    plain = len(numcodecs.Zstd(level=3).encode(depth.tobytes()))
    assert stored < 0.9 * plain, (stored, plain)  # 0.83 here; 0.54 on rendered depth
