"""IK: success on random reachable poses, trajectories tracked without flips, failures explained."""

import numpy as np
import pytest

from embodiswap.robots.ik import pose_error, solve_poses, solve_trajectory

BOUND = np.array([1e-3, np.deg2rad(0.6)])


@pytest.mark.parametrize("name", ["ur10_2f85", "panda"])
def test_random_reachable_poses_solved(robots, name):
    """>= 99% of 200 random reachable tool poses within 1 mm and 0.6 degrees, inside the limits."""
    robot = robots(name)
    q_true = robot.sample_joints(200, np.random.default_rng(7))
    targets = robot.fk(q_true)
    q, err = solve_poses(robot, targets)
    ok = np.all(err <= BOUND, axis=1)
    assert ok.mean() >= 0.99
    lim = robot.joint_limits
    assert np.all(q >= lim[:, 0] - 1e-9) and np.all(q <= lim[:, 1] + 1e-9)
    # The reported error is the real one.
    np.testing.assert_allclose(pose_error(robot.fk(q), targets), err, atol=1e-9)


def _smooth_joint_path(robot, n, seed):
    rng = np.random.default_rng(seed)
    lim = robot.joint_limits
    q0 = robot.sample_joints(1, rng, shrink=0.5)[0]
    amp = np.full(robot.dof, 0.03 * n / (2 * np.pi))  # at most 0.03 rad per frame
    t = np.linspace(0, 1, n)[:, None]
    return np.clip(q0 + amp * np.sin(2 * np.pi * t + rng.uniform(0, 6, robot.dof)), lim[:, 0], lim[:, 1])


@pytest.mark.parametrize("name", ["ur10_2f85", "panda"])
def test_trajectory_tracked_without_flips(robots, name):
    robot = robots(name)
    targets = robot.fk(_smooth_joint_path(robot, 60, seed=3))
    res = solve_trajectory(robot, targets)
    assert res.joints.shape == (60, robot.dof) and res.error.shape == (60, 2)
    assert res.valid.all(), [r for r in res.reason if r]
    assert np.all(res.error <= BOUND)
    assert res.method[0] == "batch" and res.method[1:].count("track") >= 55
    assert np.abs(np.diff(res.joints, axis=0)).max() <= robot.spec.ik.max_joint_step_rad


def test_unreachable_and_missing_frames_are_marked(robots):
    robot = robots("ur10_2f85")
    targets = robot.fk(_smooth_joint_path(robot, 12, seed=5))
    targets[4, :3, 3] += [5.0, 0.0, 0.0]  # 5 m away: out of reach
    valid = np.ones(12, dtype=bool)
    valid[8] = False
    res = solve_trajectory(robot, targets, valid)
    assert not res.valid[4] and "over the bound" in res.reason[4]
    assert not res.valid[8] and "no target" in res.reason[8]
    others = np.delete(np.arange(12), [4, 8])
    assert res.valid[others].all()
    assert res.error[4, 0] > 1.0
    # After the lost frame tracking restarts with the batched solve.
    assert res.method[5] == "batch"


def test_joint_jump_is_a_flip(robots):
    """A target that needs a far configuration from the previous frame is refused, with the joint named."""
    robot = robots("ur10_2f85")
    settings = robot.spec.ik.model_copy(update={"max_joint_step_rad": 0.05})
    q0 = robot.sample_joints(1, np.random.default_rng(1), shrink=0.5)[0]
    q = np.stack([q0, q0 + 0.01, q0 + 0.51])  # then every joint moves 0.5 rad in one frame
    res = solve_trajectory(robot, robot.fk(q), settings=settings)
    assert res.valid[:2].all()
    assert not res.valid[2] and "jumps" in res.reason[2] and "a flip" in res.reason[2]
