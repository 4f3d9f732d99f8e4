"""The generic manifest source: one clip per CSV row, relative paths, bad rows on their clip."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.storage import video as vio
from embodiswap.storage.dataset import ClipAttrs, Dataset
from embodiswap.storage.sources import epic, manifest, video_source


def test_manifest_rows_become_clips(tmp_path, shared_data):
    (tmp_path / "videos").mkdir()
    (tmp_path / "videos" / "kitchen.mp4").symlink_to(shared_data / "video" / "hawor_kitchen_plate.mp4")
    csv = tmp_path / "clips.csv"
    csv.write_text(
        "video,start_frame,stop_frame,action,hand,clip_id,intrinsics\n"
        f"videos/kitchen.mp4,30,36,place,left,plate-down,{shared_data / 'camera' / 'hd1080_intrinsics.json'}\n"
        "videos/kitchen.mp4,,5,open,right,,\n"
        "videos/kitchen.mp4,0,4,wave,right,,\n"
        "videos/gone.mp4,0,4,cut,right,,\n"
        "videos/kitchen.mp4,100,200,pour,right,,\n"
    )
    entries = manifest.scan(csv, size=(96, 54))
    ids = [e["clip_id"] for e in entries]
    assert ids == ["plate-down", "manifest-kitchen-0-5", "manifest-kitchen-0-4", "manifest-gone-0-4",
                   "manifest-kitchen-100-200"]
    first = entries[0]
    assert first["attrs"]["hand"] == "left" and first["attrs"]["action"] == "place" and first["attrs"]["num_frames"] == 6
    assert np.asarray(first["attrs"]["K"])[0, 0] == pytest.approx(1057.73 * 96 / 1920, rel=1e-3)  # scaled file K
    errors = {e["clip_id"]: e["source"]["error"]["problem"] for e in entries if e["source"].get("error")}
    assert "action 'wave'" in errors["manifest-kitchen-0-4"]
    assert "gone.mp4 does not exist" in errors["manifest-gone-0-4"]
    assert "past the end of kitchen.mp4 (121 frames)" in errors["manifest-kitchen-100-200"]
    ds = Dataset.create(tmp_path / "m.zarr")
    clip = ds.create_clip("plate-down", ClipAttrs.model_validate(first["attrs"]))
    video_source.write_range_arrays(clip, first["source"])
    assert clip.read_array("source/rgb").shape == (6, 54, 96, 3)
    bad = next(e for e in entries if e["clip_id"] == "manifest-kitchen-0-4")
    with pytest.raises(vio.SourceError, match="wave"):
        video_source.write_range_arrays(clip, bad["source"])


def test_a_manifest_without_its_columns_is_refused(tmp_path):
    (tmp_path / "m.csv").write_text("path,action\nx.mp4,open\n")
    with pytest.raises(epic.EpicError, match="no column"):
        manifest.scan(tmp_path / "m.csv")
