"""The robot part of the robot steps' cache keys."""

import json
import shutil

from embodiswap.robots import robot as robot_mod
from embodiswap.tasks.robot_io import robot_identity


def test_a_new_calibration_of_a_built_in_robot_changes_its_identity(tmp_path, monkeypatch):
    src = robot_mod.builtin_robots()["panda"]
    shutil.copytree(src, tmp_path / "panda")
    monkeypatch.setattr(robot_mod, "ASSETS", tmp_path)
    before = robot_identity("panda")
    assert before == robot_identity("panda")  # stable: a rerun finds its cache
    spec = json.loads((tmp_path / "panda" / "robot.json").read_text())
    spec["T_tool_hand"][0][3] = 0.01
    (tmp_path / "panda" / "robot.json").write_text(json.dumps(spec))
    assert robot_identity("panda") != before  # the ik, render, retarget and quality steps recompute


def test_a_urdf_path_is_known_by_its_name_and_bytes(tmp_path):
    (tmp_path / "1").mkdir()
    (tmp_path / "2").mkdir()
    a, b = tmp_path / "1" / "arm.urdf", tmp_path / "2" / "arm.urdf"
    a.write_text("<robot name='x'/>")
    b.write_text("<robot name='x'/>")
    assert robot_identity(str(a)) == robot_identity(str(b))
    b.write_text("<robot name='y'/>")
    assert robot_identity(str(a)) != robot_identity(str(b))


def test_a_spec_file_is_known_by_its_calibration_and_its_urdf(tmp_path):
    (tmp_path / "arm.urdf").write_text("<robot name='x'/>")
    spec = tmp_path / "robot.json"
    spec.write_text(json.dumps({"urdf": "arm.urdf"}))
    before = robot_identity(str(spec))
    spec.write_text(json.dumps({"urdf": "arm.urdf", "tool_link": "b"}))
    after = robot_identity(str(spec))
    (tmp_path / "arm.urdf").write_text("<robot name='y'/>")
    assert len({before, after, robot_identity(str(spec))}) == 3
