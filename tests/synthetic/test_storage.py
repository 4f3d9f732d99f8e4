"""Synthetic clips are deterministic, land in the dataset intact, and the command works."""

import numpy as np
import pytest
from pydantic import ValidationError

from embodiswap.flows.cli import main
from embodiswap.storage.dataset import Dataset
from embodiswap.storage.sources.synthetic import (
    ARRAY_NAMES,
    SynthSettings,
    clip_id,
    generate_clip,
    write_clips,
    write_clips_report,
)

TINY = SynthSettings(actions=["pour", "place"], frames=3, size="96x72", seed=7)


def test_same_seed_gives_byte_identical_clips():
    a, b = generate_clip("pour", 0, TINY), generate_clip("pour", 0, TINY)
    for name, arr in a.arrays().items():
        other = b.arrays()[name]
        assert arr.dtype == other.dtype and arr.tobytes() == other.tobytes(), name
    assert a.extra == b.extra
    c = generate_clip("pour", 0, TINY.model_copy(update={"seed": 8}))
    assert not np.array_equal(a.rgb, c.rgb)
    d = generate_clip("pour", 1, TINY)
    assert not np.array_equal(a.keypoints_3d, d.keypoints_3d)


def test_clip_ids_are_deterministic():
    assert clip_id("open", 3, SynthSettings(seed=5)) == "synth-open-s5-003"
    assert clip_id("cut", 0, SynthSettings(seed=0, hand="left")) == "synth-cut-s0-000-left"


def test_written_clips_read_back_and_rewrite_identically(tmp_path):
    ds = Dataset.create(tmp_path / "s.zarr")
    ids = write_clips(ds, TINY, progress=False)
    assert ids == ["synth-pour-s7-000", "synth-place-s7-000"]
    mem = generate_clip("place", 0, TINY)
    clip = ds.clip(ids[1])
    info = clip.info
    assert (info.source, info.action, info.hand, info.num_frames, tuple(info.size)) == ("synthetic", "place", "right", 3, (96, 72))
    np.testing.assert_allclose(info.K, mem.K)
    assert info.extra["generator"]["settings"]["seed"] == 7 and info.extra["dominant_hand"] == "right"
    assert set(ARRAY_NAMES) <= set(clip.array_names())
    for name, arr in mem.arrays().items():
        got = clip.read_array(name)
        assert got.dtype == arr.dtype and got.shape == arr.shape, name
        if name.endswith("rgb"):  # the dataset's image codec may be lossy
            assert np.abs(got.astype(int) - arr).mean() < 4, name
        else:
            assert got.tobytes() == arr.tobytes(), name
    first = {n: clip.read_array(n).tobytes() for n in ARRAY_NAMES}
    rows = write_clips_report(ds, TINY, progress=False)
    assert all(r.skipped for r in rows)
    rows = write_clips_report(ds, TINY, progress=False, force=True)
    assert not any(r.skipped for r in rows)
    assert {n: clip.read_array(n).tobytes() for n in ARRAY_NAMES} == first
    assert ds.clip(ids[1]).info.content_hash == info.content_hash


def test_settings_are_checked():
    with pytest.raises(ValidationError, match="unknown action"):
        SynthSettings(actions="open,stir")
    with pytest.raises(ValidationError, match="WxH"):
        SynthSettings(size="320by240")
    with pytest.raises(ValidationError, match="frames"):
        SynthSettings(frames=1)
    assert SynthSettings(actions="open, cut").actions == ["open", "cut"]
    assert SynthSettings(size="640X480").width_height == (640, 480)


def test_synth_command_writes_and_reports(tmp_path, capsys):
    out = tmp_path / "cli.zarr"
    argv = ["synth", "--out", str(out), "--actions", "cut", "--frames", "3", "--size", "64x48", "--seed", "2", "--no-progress"]
    assert main(argv) == 0
    assert "synth-cut-s2-000" in capsys.readouterr().out
    ds = Dataset.open(out)
    assert ds.clip_ids() == ["synth-cut-s2-000"]
    assert ds.clip("synth-cut-s2-000").info.num_frames == 3
    assert main(["synth", "--out", str(out), "--size", "tiny", "--no-progress"]) == 2
    assert "--size" in capsys.readouterr().err
