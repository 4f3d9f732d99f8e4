"""The UR adapter's dry run: commands recorded, out-of-range or too-fast targets refused before sending."""

import numpy as np
import pytest

from embodiswap.robots.robot import load_robot
from embodiswap.robots.ur import SafetyError, URLimits, URRobot, WorkspaceBox


@pytest.fixture(scope="module")
def robot():
    return load_robot("ur10_2f85")


def _arm(robot, task="place", **limits):
    q0 = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    cam = lambda: (np.zeros((60, 80, 3), np.uint8), np.array([[80.0, 0, 40], [0, 80.0, 30], [0, 0, 1]]), np.eye(4))  # noqa: E731
    return URRobot(robot, cam, np.eye(4), task, control_dt_s=0.4, limits=URLimits(**limits), dry_run=True, q_start=q0)


def _shift(arm, dx):
    T = arm.T_world_hand.copy()
    T[:3, 3] += dx
    return T


def test_dry_run_logs_a_move(robot):
    arm = _arm(robot)
    rec = arm.step(_shift(arm, [0.0, 0.0, -0.03]))
    assert [c[0] for c in arm.log] == ["moveJ"]
    np.testing.assert_allclose(arm.T_world_hand[:3, 3], rec.T_world_hand_target[:3, 3], atol=1e-3)


def test_the_start_point_is_where_the_hand_was_at_the_first_observation(robot):
    arm = _arm(robot, task="open")
    start = arm.T_world_hand[:3, 3].copy()
    np.testing.assert_allclose(arm.observe().start_camera, start, atol=1e-9)  # the camera pose is the identity here
    arm.step(_shift(arm, [0.0, -0.02, 0.0]))
    obs = arm.observe()
    assert np.linalg.norm(obs.T_camera_hand[:3, 3] - start) > 0.015  # the hand moved, the start did not
    np.testing.assert_allclose(obs.start_camera, start, atol=1e-9)


def test_compliant_tasks_use_force_mode(robot):
    arm = _arm(robot, task="open")
    arm.step(_shift(arm, [0.0, -0.02, 0.0]))
    assert [c[0] for c in arm.log] == ["forceMode", "moveJ", "forceModeStop"]
    assert np.linalg.norm(arm.log[0][1]["wrench"][:3]) == pytest.approx(URLimits().compliant_force_n)


def test_refuses_targets_outside_the_box(robot):
    arm = _arm(robot, workspace=WorkspaceBox(lower=(-2, -2, 0.5), upper=(2, 2, 2)), max_tool_speed=10, max_joint_speed=10)
    low = arm.T_world_hand[2, 3] < 0.5
    assert low  # the start is below the box's floor, so any nearby target is outside
    with pytest.raises(SafetyError, match="outside the workspace box"):
        arm.step(_shift(arm, [0.0, 0.0, 0.01]))
    assert arm.log == []


def test_refuses_too_fast_moves(robot):
    arm = _arm(robot, max_tool_speed=0.05)
    with pytest.raises(SafetyError, match="m/s at the tool"):
        arm.step(_shift(arm, [0.0, 0.0, -0.1]))  # 0.1 m in 0.4 s = 0.25 m/s
    arm = _arm(robot, max_joint_speed=0.05)
    with pytest.raises(SafetyError, match="rad/s at a joint"):
        arm.step(_shift(arm, [0.05, 0.0, -0.05]))
    assert arm.log == []


def test_real_connection_needs_the_package(robot, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_rtde(name, *a, **k):
        if name.startswith("rtde_"):
            raise ImportError(name)
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rtde)
    with pytest.raises(ImportError, match=r"embodiswap\[ur\]"):
        URRobot(robot, lambda: None, np.eye(4), "open", 0.2, host="192.0.2.1", dry_run=False)
