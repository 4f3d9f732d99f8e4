"""EPIC-KITCHENS-100 in: official CSVs, verb-class mapping, both layouts, fps, the GoPro prior,
seek-only decoding, and a clear failure on the clip for every bad row."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from epic_layout import ROWS, make_epic_root, write_annotations

from embodiswap.storage import video as vio
from embodiswap.storage.dataset import ClipAttrs, Dataset
from embodiswap.storage.sources import epic, video_source

HAWOR_FRAMES = 121


@pytest.fixture
def official(shared_data) -> Path:
    return shared_data / "annotations" / "epic100"


def _scan(root: Path, ann: Path, official: Path, **kw) -> epic.EpicScan:
    return epic.scan(epic.EpicRequest(root=root, annotations=ann, verb_classes=official / "EPIC_100_verb_classes.csv", **kw))


def _ingest(tmp_path: Path, entry: dict) -> Dataset:
    ds = Dataset.create(tmp_path / f"{entry['clip_id']}.zarr")
    clip = ds.create_clip(entry["clip_id"], ClipAttrs.model_validate(entry["attrs"]))
    clip.update_attrs(**video_source.write_range_arrays(clip, entry["source"]))  # as the ingest step records it
    return ds


def test_open_put_down_and_wash_give_two_clips(tmp_path, shared_data, official):
    root = make_epic_root(tmp_path, shared_data)
    ann = write_annotations(tmp_path / "EPIC_100_validation.csv", ROWS)
    s = _scan(root, ann, official, size=(160, 90))
    assert [(e["clip_id"], e["attrs"]["action"]) for e in s.entries] == [("epic-P01_11_0", "open"), ("epic-P01_11_1", "place")]
    assert s.skipped_verbs == {"wash": 1} and not s.failed
    e = s.entries[0]
    # EPIC counts frames from 1, both ends included: 11..18 is 8 frames, 0-based 10..17
    assert (e["source"]["start"], e["source"]["stop"], e["attrs"]["num_frames"]) == (10, 18, 8)
    assert e["attrs"]["fps"] == pytest.approx(30.0)  # no video_info: the video's own rate
    assert e["attrs"]["source"] == "epic:P01_11" and e["attrs"]["extra"]["epic"]["narration"] == "open cupboard"
    # the EPIC GoPro prior (456x256) scaled to 160x90
    prior = json.loads((shared_data / "camera" / "epic_456x256_intrinsics.json").read_text())["left"]
    assert np.asarray(epic.EPIC_PRIOR_K)[0, 0] == pytest.approx(prior["fx"]) and epic.EPIC_PRIOR_K[1][2] == prior["cy"]
    K = np.asarray(e["attrs"]["K"])
    assert K[0, 0] == pytest.approx(prior["fx"] * 160 / 456) and K[1, 1] == pytest.approx(prior["fy"] * 90 / 256)
    # ids are stable across runs, and the filters work
    assert [x["clip_id"] for x in _scan(root, ann, official, size=(160, 90)).entries] == ["epic-P01_11_0", "epic-P01_11_1"]
    assert [x["clip_id"] for x in _scan(root, ann, official, actions=("place",)).entries] == ["epic-P01_11_1"]
    assert _scan(root, ann, official, videos=("P09_01",)).entries == []
    assert len(_scan(root, ann, official, limit=1).entries) == 1


def test_fps_from_video_info_and_the_clip_frames_by_seek(tmp_path, shared_data, official):
    root = make_epic_root(tmp_path, shared_data)
    ann = write_annotations(tmp_path / "ann.csv", ROWS[1:2])
    s = _scan(root, ann, official, size=(96, 54), video_info=official / "EPIC_100_video_info.csv")
    (e,) = s.entries
    assert e["attrs"]["fps"] == pytest.approx(59.94, abs=0.01)  # the official table's rate for P01_11
    ds = _ingest(tmp_path, e)
    clip = ds.clip(e["clip_id"])
    rgb = clip.read_array("source/rgb")
    assert rgb.shape == (8, 54, 96, 3) and clip.info.fps == pytest.approx(59.94, abs=0.01)
    # seek, not a pass from frame 0: the keyframe before frame 60 is frame 55 in this file
    assert clip.attrs["ingest_decoded_frames"] < 20
    full, _ = vio.read_video(shared_data / "video" / "hawor_kitchen_plate.mp4", slice(60, 68), (96, 54))
    err = np.abs(rgb.astype(int) - full).mean(axis=(1, 2, 3))  # the same frames (stored as JPEG)
    assert err.max() < 3.0, err


def test_rgb_frames_layout(tmp_path, shared_data, official):
    root = tmp_path / "epic"
    folder = root / "P02" / "rgb_frames" / "P02_01"
    folder.mkdir(parents=True)
    src, _ = vio.read_video(shared_data / "video" / "hawor_kitchen_plate.mp4", slice(0, 20), (456, 256))
    for i, f in enumerate(src):
        cv2.imwrite(str(folder / f"frame_{i + 1:010d}.jpg"), f[:, :, ::-1])
    info = tmp_path / "video_info.csv"
    info.write_text("video_id,duration,fps,resolution\nP02_01,0.4,50.0,1920x1080\n")
    row = ["P02_01_7", "P02", "P02_01", "", "", "", "5", "12", "open fridge", "open", "3", "fridge", "12", "", ""]
    ann = write_annotations(tmp_path / "ann.csv", [row])
    (e,) = _scan(root, ann, official, video_info=info).entries
    assert e["source"]["layout"] == "frames" and e["attrs"]["size"] == [456, 256] and e["attrs"]["fps"] == 50.0
    assert np.allclose(e["attrs"]["K"], epic.EPIC_PRIOR_K)  # frames at the prior's own size
    ds = _ingest(tmp_path, e)
    rgb = ds.clip(e["clip_id"]).read_array("source/rgb")
    assert rgb.shape == (8, 256, 456, 3)
    want = cv2.imread(str(folder / "frame_0000000005.jpg"))[:, :, ::-1]
    assert np.abs(rgb[0].astype(int) - want).mean() < 3
    # without the video info a frames folder has no rate: a clear message on the clip
    (bad,) = _scan(root, ann, official).entries
    assert "frame rate is unknown" in bad["source"]["error"]["problem"] and "--video-info" in bad["source"]["error"]["fix"]


def test_bad_rows_fail_on_their_clip_and_the_others_go_on(tmp_path, shared_data, official):
    root = make_epic_root(tmp_path, shared_data)
    missing = ["P01_12_0", "P01", "P01_12", "", "", "", "1", "9", "open tap", "open", "3", "tap", "0", "", ""]
    past_end = ["P01_11_9", "P01", "P01_11", "", "", "", "100", "400", "cut onion", "cut", "7", "onion", "9", "", ""]
    unreadable = ["P01_11_8", "P01", "P01_11", "", "", "", "abc", "30", "pour water", "pour", "9", "water", "27", "", ""]
    ann = write_annotations(tmp_path / "ann.csv", [missing, ROWS[0], past_end, unreadable])
    s = _scan(root, ann, official, size=(96, 54))
    assert [e["clip_id"] for e in s.entries] == ["epic-P01_12_0", "epic-P01_11_0", "epic-P01_11_9", "epic-P01_11_8"]
    assert set(s.failed) == {"epic-P01_12_0", "epic-P01_11_9", "epic-P01_11_8"}
    assert "video P01_12 is not under" in s.failed["epic-P01_12_0"]
    assert f"past the end of video P01_11 ({HAWOR_FRAMES} frames" in s.failed["epic-P01_11_9"]
    assert "line 5" in s.failed["epic-P01_11_8"] and "start_frame is 'abc'" in s.failed["epic-P01_11_8"]
    # the failure is the clip's ingest error, with its fix
    entry = s.entries[0]
    with pytest.raises(vio.SourceError, match="P01_12 is not under .*Fix: download the video"):
        _ingest(tmp_path, entry)
    # the good clip still ingests
    assert _ingest(tmp_path, s.entries[1]).clip("epic-P01_11_0").read_array("source/rgb").shape[0] == 8


def test_a_video_shorter_than_its_header_fails_at_decoding(tmp_path, shared_data):
    with pytest.raises(vio.SourceError, match="video ends at frame 120"):
        vio.read_frame_range(shared_data / "video" / "hawor_kitchen_plate.mp4", 115, 130, (96, 54))


def test_unusable_csvs_are_refused_as_a_whole(tmp_path, shared_data, official):
    root = make_epic_root(tmp_path, shared_data)
    with pytest.raises(epic.EpicError, match="does not exist"):
        _scan(root, tmp_path / "nope.csv", official)
    (tmp_path / "wrong.csv").write_text("a,b\n1,2\n")
    with pytest.raises(epic.EpicError, match="no column"):
        _scan(root, tmp_path / "wrong.csv", official)
    with pytest.raises(epic.EpicError, match="not a folder"):
        _scan(tmp_path / "no-root", write_annotations(tmp_path / "a.csv", ROWS), official)


def test_seek_decodes_only_near_the_range(shared_data):
    path = shared_data / "video" / "hawor_kitchen_plate.mp4"
    got = vio.read_frame_range(path, 60, 64, (96, 54))
    assert got.rgb.shape == (4, 54, 96, 3) and got.source_size == (1920, 1080) and got.fps == pytest.approx(30.0)
    assert got.decoded <= 10  # from the keyframe at 55, not 64 frames from the start
    full, _ = vio.read_video(path, slice(60, 64), (96, 54))
    assert np.array_equal(full, got.rgb)
