"""`embodiswap robots list` and `embodiswap robots check` on built-in and never-seen URDFs."""

import json

import pytest

from embodiswap.flows.cli import main


def test_list_shows_builtins(capsys):
    assert main(["robots", "list", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["ur10_2f85"]["dof"] == 6 and rows["ur10_2f85"]["tool_link"] == "tcp"
    assert rows["panda"]["dof"] == 7


def test_check_a_fixture_urdf(capsys, fixtures, tmp_path):
    png = tmp_path / "p.png"
    code = main(["robots", "check", str(fixtures / "mini_arm.urdf"), "--poses", "30", "--json", "--renderer", "tiny",
                 "--preview", str(png)])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["dof"] == 6 and out["tool_link"] == "hand" and out["renderer"] == "tiny"
    assert out["ik_success_rate"] >= 0.9
    assert out["render_ms"] > 0 and out["robot_pixels"] > 100
    lo, hi = out["reach_m"]
    assert 0 <= lo < hi < 2.0  # the test arm's wrist around its shoulder, metres
    assert png.stat().st_size > 1000


def test_check_reports_a_broken_urdf(capsys, fixtures):
    assert main(["robots", "check", str(fixtures / "xacro_find.urdf")]) == 2
    err = capsys.readouterr().err
    assert "xacro_find.urdf" in err and "fix:" in err


@pytest.mark.slow
def test_check_the_shared_ur10e_urdf(capsys, shared_data, tmp_path):
    """A URDF the project has never seen (relative mesh paths, millimetre COLLADA, mimic joints)."""
    urdf = shared_data / "robots" / "ur10e_2f85" / "urdf" / "ur10e_2f85.urdf"
    assert main(["robots", "check", str(urdf), "--json", "--preview", str(tmp_path / "p.png")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["dof"] == 6 and out["ik_poses"] == 200
    assert out["ik_success_rate"] >= 0.99
    assert out["gripper_joints"] == ["finger_joint"]


def test_check_warns_of_an_arm_with_fewer_than_six_joints(capsys, fixtures, tmp_path):
    code = main(["robots", "check", str(fixtures / "sphere_arm.urdf"), "--poses", "10", "--json", "--renderer", "tiny",
                 "--preview", str(tmp_path / "p.png")])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["dof"] < 6 and any("fewer than 6" in w for w in out["warnings"])
    assert any("no gripper joints" in w for w in out["warnings"])


def test_check_of_a_six_joint_arm_with_a_gripper_warns_of_nothing(capsys, fixtures, tmp_path):
    assert main(["robots", "check", str(fixtures / "mini_arm.urdf"), "--poses", "10", "--json", "--renderer", "tiny",
                 "--preview", str(tmp_path / "p.png")]) == 0
    assert json.loads(capsys.readouterr().out)["warnings"] == []


def test_preview_draws_the_hand_frame():
    """The check's preview shows where T_tool_hand puts the hand frame: forward axis red, palm normal blue."""
    import numpy as np

    from embodiswap.robots.camera import PinholeCamera
    from embodiswap.robots.check import draw_hand_frame

    cam = PinholeCamera(np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]), 640, 480)
    image = np.full((480, 640, 3), 200, np.uint8)
    T_world_hand = np.eye(4)
    T_world_hand[:3, 3] = [0.0, 0.0, 0.5]  # half a metre in front of the camera, x to the image's right
    T_world_hand[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # z (palm normal) up in the image, y away
    draw_hand_frame(image, cam, np.eye(4), T_world_hand)
    red = (image[..., 0] > 200) & (image[..., 1] < 80) & (image[..., 2] < 80)
    blue = (image[..., 2] > 200) & (image[..., 0] < 80) & (image[..., 1] < 80)
    ys, xs = np.nonzero(red)
    assert xs.min() >= 318 and xs.max() > 390 and abs(ys.mean() - 240) < 4  # 0.08 m to the right: 80 px
    ys, xs = np.nonzero(blue)
    assert ys.max() <= 242 and ys.min() < 170 and abs(xs.mean() - 320) < 4  # up
