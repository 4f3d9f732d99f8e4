"""Checksums on new arrays, old arrays (written before them) still read, and `verify`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import zarr
from zarr.storage import LocalStore

from embodiswap.storage.codecs import parse_codec
from embodiswap.storage.dataset import DamagedArrayError, Dataset


def _old_array(clip, name: str, data: np.ndarray, codec: str) -> None:
    """An array as the code before the checksum wrote it: the same chain without crc32c."""
    folder = clip._dir.joinpath(*name.split("/"))
    zarr.create_group(clip.dataset._store, path=f"{clip._zpath}/{name.split('/')[0]}", zarr_format=3, overwrite=False)
    a = zarr.create_array(LocalStore(folder), shape=data.shape, dtype=data.dtype, chunks=(2, *data.shape[1:]),
                          chunk_key_encoding={"name": "default", "separator": "."}, zarr_format=3,
                          config={"write_empty_chunks": True}, **parse_codec(codec).zarr_codecs(data.dtype, checksum=False))
    a[...] = data


def test_new_arrays_carry_a_checksum_and_plain_zarr_reads_them(tmp_path, make_attrs):
    clip = Dataset.create(tmp_path / "d.zarr").create_clip("c0", make_attrs(num_frames=4))
    depth = np.random.default_rng(0).uniform(0.5, 2, (4, 48, 64)).astype(np.float32)
    clip.write_array("annotations/depth", depth)
    meta = json.loads((tmp_path / "d.zarr/clips/c0/annotations/depth/zarr.json").read_text())
    assert meta["codecs"][-1] == {"name": "crc32c"}
    plain = zarr.open_array(str(tmp_path / "d.zarr/clips/c0/annotations/depth"), mode="r")
    np.testing.assert_array_equal(plain[...], depth)


def test_arrays_written_before_the_checksum_keep_their_chain_and_read(tmp_path, make_attrs, make_rgb):
    ds = Dataset.create(tmp_path / "d.zarr")
    clip = ds.create_clip("c0", make_attrs(num_frames=4))
    rgb, depth = make_rgb(4), np.ones((4, 48, 64), np.float32)
    _old_array(clip, "source/rgb", rgb, "jpeg:90")
    _old_array(clip, "annotations/depth", depth, "zstd")
    assert [c["name"] for c in clip.array_info("annotations/depth")["codecs"]] == ["bytes", "blosc"]
    np.testing.assert_array_equal(clip.read_array("annotations/depth"), depth)
    assert clip.read_array("source/rgb").shape == rgb.shape
    assert ds.verify() == {}
    # a rewrite (a step run again) gets the checksum; the other array keeps its old chain
    clip.write_array("annotations/depth", depth)
    assert clip.array_info("annotations/depth")["codecs"][-1]["name"] == "crc32c"
    assert clip.array_info("source/rgb")["codecs"][-1]["name"] == "embodiswap.image_frames"
    # a missing chunk of an old array is found too (zarr alone would read zeros)
    (tmp_path / "d.zarr/clips/c0/source/rgb/c.1.0.0.0").unlink()
    with pytest.raises(DamagedArrayError, match=r"chunk c\.1\.0\.0\.0 \(frames 2-3\) is missing"):
        clip.read_array("source/rgb", frames=slice(2, 4))
    assert clip.read_array("source/rgb", frames=slice(0, 2)).shape[0] == 2  # the chunks that are there still read
    (problem,) = ds.verify()["c0"]
    assert problem.array == "source/rgb" and problem.chunk == "c.1.0.0.0"


def test_verify_reports_a_garbled_clip_and_array_metadata(tmp_path, make_attrs):
    ds = Dataset.create(tmp_path / "d.zarr")
    for cid in ("a", "b"):
        ds.create_clip(cid, make_attrs(num_frames=2)).write_array("ik/valid", np.ones(2, bool))
    (tmp_path / "d.zarr/clips/a/zarr.json").write_text("{ not json")
    (tmp_path / "d.zarr/clips/b/ik/valid/zarr.json").write_text("{")
    found = ds.verify()
    assert set(found) == {"a", "b"}
    assert "not valid JSON" in str(found["a"][0])
    assert found["b"][0].array == "ik/valid"
