"""`embodiswap info`: the report of a dataset's clips and steps (flows/commands/info.py)."""

from __future__ import annotations

import json

import numpy as np

from embodiswap.flows.cli import main
from embodiswap.storage.dataset import Dataset


def make_dataset(path, make_attrs):
    ds = Dataset.create(path, attrs={"robot": "panda"})
    a = ds.create_clip("open-0", make_attrs(num_frames=6, action="open"))
    a.write_array("ik/valid", np.ones(6, bool))
    a.mark_step("ingest", key="k", seconds=0.4)
    a.mark_step("ik", key="k", status="failed", reason="target out of reach in 4 of 6 frames", seconds=1.5)
    b = ds.create_clip("pour-0", make_attrs(num_frames=12, action="pour"))
    b.mark_step("ingest", key="k", seconds=0.2)
    return ds


def test_info_json(tmp_path, make_attrs, capsys):
    ds = make_dataset(tmp_path / "d.zarr", make_attrs)
    assert main(["info", str(ds.path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["path"] == str(ds.path) and report["schema_version"] == 1
    assert report["attrs"] == {"robot": "panda"}
    by_id = {c["id"]: c for c in report["clips"]}
    assert list(by_id) == ["open-0", "pour-0"]
    assert by_id["open-0"]["action"] == "open" and by_id["pour-0"]["num_frames"] == 12
    assert by_id["open-0"]["size"] == [64, 48] and by_id["open-0"]["hand"] == "right"
    assert by_id["open-0"]["steps"]["ik"] == {"status": "failed", "reason": "target out of reach in 4 of 6 frames", "seconds": 1.5}
    assert by_id["open-0"]["arrays"] == ["ik/valid"]
    summary = report["summary"]
    assert summary["clips"] == 2 and summary["frames"] == 18 and summary["actions"] == {"open": 1, "pour": 1}
    assert summary["steps"] == {"ingest": {"done": 2}, "ik": {"failed": 1, "missing": 1}}
    assert list(summary["steps"]) == ["ingest", "ik"], "steps in pipeline order"


def test_info_tables_show_failures_with_their_reason(tmp_path, make_attrs, capsys):
    ds = make_dataset(tmp_path / "d.zarr", make_attrs)
    assert main(["info", str(ds.path)]) == 0
    out = capsys.readouterr().out
    assert "open-0" in out and "pour-0" in out and "64x48" in out
    assert "target out of reach in 4 of 6 frames" in out
    assert "failed" in out and "done" in out


def test_info_on_a_non_dataset_fails_clearly(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nothing.zarr")]) == 2
    err = capsys.readouterr().err
    assert "no dataset at" in err and "nothing.zarr" in err


def test_info_reports_a_clip_with_bad_attributes_and_goes_on(tmp_path, make_attrs, capsys):
    ds = make_dataset(tmp_path / "d.zarr", make_attrs)
    meta_path = ds.path / "clips/pour-0/zarr.json"
    meta = json.loads(meta_path.read_text())
    del meta["attributes"]["hand"]
    meta_path.write_text(json.dumps(meta))
    assert main(["info", str(ds.path), "--json"]) == 0
    by_id = {c["id"]: c for c in json.loads(capsys.readouterr().out)["clips"]}
    assert "hand" in by_id["pour-0"]["error"] and by_id["open-0"]["action"] == "open"
    assert main(["info", str(ds.path)]) == 0
    assert "bad attributes" in capsys.readouterr().out


def test_info_shows_how_much_of_each_clip_has_a_hand_a_robot_and_a_label(tmp_path, make_attrs, capsys):
    ds = make_dataset(tmp_path / "d.zarr", make_attrs)
    ds.clip("open-0").update_attrs(hands_detection_rate=0.5, ik_valid_fraction=0.25, labels_valid_fraction=0.125,
                                   ik_valid_of_hand_frames=0.5, labels_valid_of_possible=0.875)
    assert main(["info", str(ds.path), "--json"]) == 0
    by_id = {c["id"]: c for c in json.loads(capsys.readouterr().out)["clips"]}
    assert by_id["open-0"]["yield"] == {"hands": 0.5, "robot": 0.25, "labels": 0.125, "robot_of_hand": 0.5,
                                        "labels_of_possible": 0.875, "misfits": None, "not_wearer": None,
                                        "skin_arms": None}
    assert by_id["pour-0"]["yield"] is None  # its hands step has not run
    assert main(["info", str(ds.path)]) == 0
    out = capsys.readouterr().out
    assert "robot drawn" in out and "50%" in out and "25%" in out and "12%" in out
    assert "labelled / can be" in out and "88%" in out
