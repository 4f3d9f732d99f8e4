"""Every built-in robot folder: provenance README, LICENSE, CHANGELOG, a spec that loads, small size."""

import json
import re

import numpy as np
import pytest

from embodiswap.robots.robot import ASSETS, builtin_robots
from embodiswap.robots.spec import RobotSpec

FOLDERS = sorted(p for p in ASSETS.iterdir() if p.is_dir() and not p.name.startswith(("_", ".")))


def test_expected_robots_are_built_in():
    assert {"ur10_2f85", "panda"} <= set(builtin_robots())
    assert [f.name for f in FOLDERS] == sorted(builtin_robots())  # no folder without a robot.json


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.name)
def test_folder_documents_its_provenance(folder):
    readme = (folder / "README.md").read_text()
    steps = re.findall(r"^\s*(\d+)\.\s", readme, flags=re.M)
    assert len(steps) >= 2 and steps[:2] == ["1", "2"], "README must give the provenance as numbered steps"
    assert "icense" in readme
    assert len((folder / "LICENSE").read_text()) > 200
    assert re.search(r"^## \d+\.\d+\.\d+", (folder / "CHANGELOG.md").read_text(), flags=re.M)
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    assert size < 10 * 2**20, f"{folder.name} commits {size / 2**20:.1f} MB"


@pytest.mark.parametrize("name", sorted(builtin_robots()))
def test_robot_loads_with_its_spec(robots, name):
    spec = RobotSpec.model_validate(json.loads((builtin_robots()[name] / "robot.json").read_text()))
    robot = robots(name)
    assert robot.tool_link == spec.tool_link
    assert robot.dof >= 6
    assert robot.urdf.meshes and all(p.is_file() for p in robot.urdf.meshes)
    lo, hi = robot.gripper.aperture_range_m
    assert 0 <= lo < hi < 0.2
    # Closing the gripper moves its joints monotonically along the curve.
    q = robot.gripper.joint_values(np.linspace(lo, hi, 5))
    assert np.all(np.diff(q[:, 0]) != 0)


def test_ur10_dimensions_match_the_dh_parameters(robots):
    """REFERENCE.md UR10 DH: d1 0.1273, a2 -0.612, a3 -0.5723, d4 0.163941, d5 0.1157, d6 0.0922."""
    ur = robots("ur10_2f85")
    import torch

    with torch.no_grad():
        frames = ur.chain.forward_kinematics(torch.zeros(1, 6, dtype=torch.float64), end_only=False)
    p = {k: v.get_matrix().numpy()[0, :3, 3] for k, v in frames.items()}
    assert p["shoulder_link"][2] == pytest.approx(0.1273)
    assert np.linalg.norm(p["forearm_link"][[0, 2]] - p["upper_arm_link"][[0, 2]]) == pytest.approx(0.612)
    assert np.linalg.norm(p["wrist_1_link"][[0, 2]] - p["forearm_link"][[0, 2]]) == pytest.approx(0.5723)
    # Gripper pads 92.4 mm apart fully open and 7.9 mm at 0.8 rad (REFERENCE.md).
    assert ur.gripper.aperture_range_m == pytest.approx((0.0079, 0.0924), abs=2e-4)


def test_user_spec_overrides_only_the_fields_it_sets():
    from embodiswap.robots.robot import load_robot
    from embodiswap.robots.spec import IKSettings

    robot = load_robot("ur10_2f85", RobotSpec(ik=IKSettings(max_position_error_m=5e-4)))
    assert robot.spec.ik.max_position_error_m == 5e-4
    assert robot.tool_link == "tcp" and robot.gripper.aperture_range_m[1] == pytest.approx(0.09236)


def test_robot_survives_pickling_for_process_pools(robots):
    import pickle

    from embodiswap.robots.ik import solve_trajectory

    robot = robots("panda")
    solve_trajectory(robot, robot.fk(np.zeros((1, 7)) + 0.1))  # creates its PyBullet client
    clone = pickle.loads(pickle.dumps(robot))
    assert "_ik_solver" not in clone.__dict__
    res = solve_trajectory(clone, clone.fk(np.zeros((2, 7)) + 0.1))
    assert res.valid.all()
