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
    # After the lost frame, tracking goes on from the last good frame (no batched re-solve).
    assert res.method[5] == "track" and res.method[9] == "track"


def test_joint_jump_is_a_flip(robots):
    """A target that needs a far configuration from the previous frame is refused, with the joint named:
    the tool moves 15 cm without turning, so the target's turn allows nothing beyond the bound."""
    robot = robots("ur10_2f85")
    settings = robot.spec.ik.model_copy(update={"max_joint_step_rad": 0.05})
    q0 = robot.sample_joints(1, np.random.default_rng(1), shrink=0.5)[0]
    targets = robot.fk(np.stack([q0, q0 + 0.01, q0 + 0.01]))
    targets[2, :3, 3] += targets[2, :3, :3] @ np.array([0.0, 0.15, 0.0])
    res = solve_trajectory(robot, targets, settings=settings)
    assert res.valid[:2].all()
    assert not res.valid[2] and "jumps" in res.reason[2] and "a flip" in res.reason[2]
    assert np.all(res.error[2] <= BOUND)  # reached, but too far from the previous joints


def test_a_wrist_turning_with_the_hand_is_no_flip(robots):
    """The tool turns 0.5 rad about its own axis in one frame (a hand turning fast): the last wrist
    joint follows by about that much, over `max_joint_step_rad` (0.35) but explained by the
    target's own turn, so the frame stays valid; other joints barely move."""
    from embodiswap.robots.geometry import rot_axis

    robot = robots("ur10_2f85")
    q0 = robot.sample_joints(1, np.random.default_rng(2), shrink=0.5)[0]
    targets = robot.fk(np.stack([q0, q0 + 0.01]))
    turned = targets[1].copy()
    turned[:3, :3] = turned[:3, :3] @ rot_axis([0.0, 0.0, 1.0], 0.5)  # the tool's z axis: the last joint's
    res = solve_trajectory(robot, np.concatenate([targets, turned[None]]))
    assert res.valid.all(), res.reason
    dq = np.abs(res.joints[2] - res.joints[1])
    assert dq.max() > robot.spec.ik.max_joint_step_rad and np.argmax(dq) == robot.dof - 1


def test_base_link_below_the_root(fixtures, tmp_path):
    """A URDF rooted at a `world` link: IK and rendering use the chosen base link's frame."""
    from embodiswap.robots.robot import load_robot
    from embodiswap.robots.spec import RobotSpec

    text = (fixtures / "mini_arm.urdf").read_text().replace('filename="meshes/', f'filename="{fixtures}/meshes/')
    text = text.replace('<robot name="mini_arm">', '<robot name="mini_arm_world">\n  <link name="world"/>\n'
                        '  <joint name="world_to_base" type="fixed"><parent link="world"/><child link="base"/>'
                        '<origin xyz="0.3 -0.2 0.1" rpy="0 0 1.2"/></joint>')
    (tmp_path / "w.urdf").write_text(text)
    on_world = load_robot(tmp_path / "w.urdf")
    on_base = load_robot(tmp_path / "w.urdf", RobotSpec(base_link="base"))
    assert on_world.base_link == "world" and on_base.base_link == "base"
    q = on_base.sample_joints(4, np.random.default_rng(0), shrink=0.3)
    T_world = on_world.fk(q)
    np.testing.assert_allclose(on_base.T_root_base @ on_base.fk(q), T_world, atol=1e-6)
    q_sol, err = solve_poses(on_base, on_base.fk(q))  # independent poses, not a trajectory
    assert np.all(err <= BOUND)
    np.testing.assert_allclose(on_base.T_root_base @ on_base.fk(q_sol), T_world, atol=2e-3)
    # PyBullet tracking works in the base frame too.
    res = solve_trajectory(on_base, on_base.fk(_smooth_joint_path(on_base, 10, seed=2)))
    assert res.valid.all() and res.method.count("track") == 9
    from embodiswap.robots.camera import PinholeCamera, look_at
    from embodiswap.robots.render import RobotRenderer

    cam = PinholeCamera.from_fov(160, 120, 60)
    T_cam = look_at([1.5, 1.0, 1.0], [0.3, -0.2, 0.4])
    with RobotRenderer(on_world, cam) as a, RobotRenderer(on_base, cam) as b:
        ma = a.render(q[0], 0.0, np.eye(4), T_cam)[2]
        mb = b.render(q[0], 0.0, on_base.T_root_base, T_cam)[2]  # base placed where the URDF puts it
    assert ma.sum() > 100 and np.array_equal(ma, mb)


def test_refine_gives_up_on_a_target_out_of_reach(robots):
    """The polish stops a row whose error no longer falls (a target 3 m away) after a few steps,
    while a reachable target next to it is still polished to the bounds."""
    from embodiswap.robots.ik import numpy_chain, refine

    robot = robots("ur10_2f85")
    q0 = robot.sample_joints(2, np.random.default_rng(5), shrink=0.5)
    targets = robot.fk(q0 + 0.05)
    targets[1, :3, 3] += 3.0  # far out of reach
    chain = numpy_chain(robot)
    calls = []
    real = chain.fk_jacobian
    chain.fk_jacobian = lambda q: (calls.append(len(q)), real(q))[1]
    try:
        q = refine(robot, q0, targets, 200, robot.spec.ik)
    finally:
        del chain.fk_jacobian
    err = pose_error(robot.fk(q), targets)
    assert np.all(err[0] <= BOUND) and err[1, 0] > 1.0
    assert sum(n == 2 for n in calls) <= 15  # the far row was dropped after a few steps, not 200
    assert len(calls) < 60


def test_refine_on_a_leash_stops_where_it_leaves_its_start(robots):
    """With a leash a row stops once a joint has moved more than that from its start (the polish
    from the last good frame, whose far results the joint-step bound refuses); a row whose
    solution lies within it is polished to the bounds as without one."""
    from embodiswap.robots.ik import refine

    robot = robots("ur10_2f85")
    q0 = robot.sample_joints(2, np.random.default_rng(6), shrink=0.5)
    targets = robot.fk(q0 + np.array([[0.02] * 6, [1.2] * 6]))  # near, and 1.2 rad away
    free = refine(robot, q0, targets, 60, robot.spec.ik)
    held = refine(robot, q0, targets, 60, robot.spec.ik, leash=0.3)
    assert np.all(pose_error(robot.fk(free), targets) <= BOUND)  # both reachable without a leash
    np.testing.assert_array_equal(held[0], free[0])
    assert 0.3 < np.abs(held[1] - q0[1]).max() <= 0.3 + 0.5  # stopped after the step that left it
    assert np.any(pose_error(robot.fk(held[1:]), targets[1:]) > BOUND)


def test_init_solves_and_resume_give_the_full_solve(robots):
    """`init_solves` keeps a q_init that meets the bounds on the first frame (no batched solve; one
    that does not is solved as before), and `resume` from a quick trajectory gives the same frames
    as solving with fallbacks from the start, also after the quick one lost a frame."""
    robot = robots("ur10_2f85")
    path = _smooth_joint_path(robot, 20, seed=7)
    targets = robot.fk(path)
    targets[9, :3, 3] += [5.0, 0.0, 0.0]  # out of reach: the quick trajectory loses frame 9
    res = solve_trajectory(robot, targets, q_init=path[0], init_solves=True)
    assert res.method[0] == "init" and np.array_equal(res.joints[0], path[0])
    far = np.clip(path[0] + 0.5, robot.joint_limits[:, 0], robot.joint_limits[:, 1])  # not a solution
    assert solve_trajectory(robot, targets, q_init=far, init_solves=True).method[0] == "batch"
    assert solve_trajectory(robot, targets, q_init=path[0]).method[0] == "batch"  # off by default
    quick = solve_trajectory(robot, targets, q_init=path[0], batch_fallback=False, init_solves=True)
    assert not quick.valid[9] and quick.valid[:9].all()
    resumed = solve_trajectory(robot, targets, q_init=path[0], init_solves=True, resume=quick)
    assert np.array_equal(resumed.joints, res.joints) and np.array_equal(resumed.valid, res.valid)
    assert resumed.reason == res.reason and resumed.method == res.method
    assert np.array_equal(np.nan_to_num(resumed.error, nan=-1), np.nan_to_num(res.error, nan=-1))


def test_a_dropped_robot_frees_its_ik_client():
    # PyBullet keeps a connected client's world (the robot's meshes) until it is disconnected: a
    # process that loaded a robot per simulated trial grew by about 44 MB a trial
    from embodiswap.robots._pybullet import pybullet
    from embodiswap.robots.ik import _solver
    from embodiswap.robots.robot import load_robot

    pb = pybullet()
    robot = load_robot("ur10_2f85")
    client = _solver(robot).client
    assert pb.isConnected(client)
    del robot  # no garbage collection: nothing holds the robot in a cycle
    assert not pb.isConnected(client)
    robot = load_robot("ur10_2f85")
    s = _solver(robot)
    second = s.client
    s.close()
    assert not pb.isConnected(second) and _solver(robot).client is not None  # closed, a new one on next use


def test_an_arm_of_five_joints_reaches_the_position_and_turns_as_near_as_it_can(tmp_path):
    """Fewer than 6 joints cannot meet every orientation at a position: such an arm gets a small
    orientation weight (UNDERACTUATED_IK), so IK meets the position bound and leaves the turn it
    cannot make; with the full weight the same poses miss the position by centimetres."""
    from urdf_samples import jaw_arm_urdf

    from embodiswap.robots.geometry import rot_axis
    from embodiswap.robots.ik import numpy_chain, pose_error, solve_poses
    from embodiswap.robots.robot import load_robot
    from embodiswap.robots.spec import UNDERACTUATED_IK

    (tmp_path / "arm5.urdf").write_text(jaw_arm_urdf("moving_jaw"))
    robot = load_robot(tmp_path / "arm5.urdf")
    assert robot.dof == 5 and robot.spec.ik.orientation_weight == UNDERACTUATED_IK["orientation_weight"]
    q = robot.sample_joints(12, np.random.default_rng(1), shrink=0.6)
    T = numpy_chain(robot).fk(q)
    T[:, :3, :3] = T[:, :3, :3] @ rot_axis([1.0, 0.3, 0.0], np.deg2rad(10.0))  # a turn it cannot make at that point
    _, err = solve_poses(robot, T)
    assert np.median(err[:, 0]) < robot.spec.ik.max_position_error_m
    assert np.all(np.rad2deg(err[:, 1]) < 12.0)
    full = robot.spec.ik.model_copy(update={"orientation_weight": 1.0})
    _, err_full = solve_poses(robot, T, full)
    assert np.median(err_full[:, 0]) > 5 * robot.spec.ik.max_position_error_m
    # a 6-joint arm keeps the full weight
    assert load_robot("panda").spec.ik.orientation_weight == 1.0
    assert pose_error(T[:1], T[:1])[0, 0] == 0.0


@pytest.mark.parametrize("name", ["ur10_2f85", "panda"])
def test_tracked_together_as_tracked_alone(robots, name):
    """`track_trajectories` (rows at other bases, tracked in one batch) gives each row what the
    quick `solve_trajectory` gives it alone: the same valid frames and, on a 6-joint arm, the same
    joints to the polish's tolerance; a row whose q_init misses the first frame is solved alone."""
    from embodiswap.robots.geometry import rot_z
    from embodiswap.robots.ik import track_trajectories

    robot = robots(name)
    path = _smooth_joint_path(robot, 30, seed=4)
    T_world_tool = robot.fk(path)  # in the first base's frame
    bases = np.tile(np.eye(4), (3, 1, 1))
    bases[1, :3, 3] = [0.01, -0.02, 0.0]  # the same branch, a little off
    bases[2, :3, :3] = rot_z(0.02)
    T_base_tool = np.linalg.inv(bases)[:, None] @ T_world_tool[None]
    valid = np.ones(30, bool)
    valid[12] = False  # a frame without a target is held
    q0 = np.stack([path[0], solve_poses(robot, T_base_tool[1, :1], seeds=path[:1])[0][0], path[0] + 0.4])
    out = track_trajectories(robot, T_base_tool, valid, q0)
    for k, res in enumerate(out):
        alone = solve_trajectory(robot, T_base_tool[k], valid, q_init=q0[k], batch_fallback=False, init_solves=True)
        assert np.array_equal(res.valid, alone.valid), k
        assert res.valid[valid].all() and not res.valid[12] and res.method[12] == "none"
        assert np.all(res.error[valid] <= BOUND)
        if robot.dof == 6:
            np.testing.assert_allclose(res.joints[valid], alone.joints[valid], atol=2e-3)
    assert out[0].method[0] == "init" and out[2].method[0] == "batch"  # row 2's q_init is no solution
    assert np.array_equal(out[0].joints[0], path[0])


def test_tracking_together_loses_and_regains_a_row(robots):
    """A frame out of one row's reach is lost on that row only (the other rows tracked on); the
    row tracks on from its last good frame when the hand is back in reach."""
    from embodiswap.robots.ik import track_trajectories

    robot = robots("ur10_2f85")
    path = _smooth_joint_path(robot, 20, seed=7)
    targets = np.repeat(robot.fk(path)[None], 2, axis=0)
    targets[1, 8:11, :3, 3] += [5.0, 0.0, 0.0]  # out of reach for row 1, three frames
    out = track_trajectories(robot, targets, np.ones(20, bool), np.stack([path[0], path[0]]))
    assert out[0].valid.all()
    assert not out[1].valid[8:11].any() and out[1].valid[:8].all() and out[1].valid[11:].all()
    assert "over the bound" in out[1].reason[8] and out[1].reason[11] == ""
    np.testing.assert_allclose(out[1].joints[11:], out[0].joints[11:], atol=2e-3)
