"""Base placement: deterministic, behind and below the camera, reaches the clip with margin."""

import numpy as np
import pytest

from embodiswap.robots.camera import look_at
from embodiswap.robots.ik import solve_trajectory
from embodiswap.robots.placement import place_base
from embodiswap.robots.spec import PlacementSettings


def _clip(n=40):
    """A head-mounted camera looking down at a table, a hand moving 0.4-0.6 m in front of it."""
    T_world_camera = np.stack([look_at([0.02 * np.sin(t / 7), 0.0, 1.5], [0.0, 0.6, 0.8]) for t in range(n)])
    T_world_tool = T_world_camera.copy()
    for t in range(n):
        offset = np.array([0.08 * np.sin(t / 6), 0.1 + 0.03 * np.cos(t / 5), 0.45 + 0.1 * t / n])
        T_world_tool[t, :3, 3] = T_world_camera[t, :3, 3] + T_world_camera[t, :3, :3] @ offset
    return T_world_tool, T_world_camera


@pytest.mark.parametrize("name", ["ur10_2f85", "panda"])
def test_placement_reaches_the_clip_like_a_human_arm(robots, name):
    robot = robots(name)
    T_world_tool, T_world_camera = _clip()
    valid = np.ones(len(T_world_tool), bool)
    valid[5] = False
    T_world_tool[5] = np.nan
    p = place_base(robot, T_world_tool, valid, T_world_camera, hand="right")
    assert p.margin_m >= robot.spec.placement.margin_m
    assert p.ik_checked > 0 and p.ik_solved == p.ik_checked
    assert np.isnan(p.margins_m[5]) and np.nanmin(p.margins_m) == pytest.approx(p.margin_m)
    cam = T_world_camera[:, :3, 3].mean(0)
    forward = T_world_camera[0, :3, 2] * [1, 1, 0]
    base = p.T_world_base[:3, 3]
    assert base[2] < cam[2] - 0.1  # below the camera
    assert np.dot(base - cam, forward) <= 0  # behind the camera plane
    np.testing.assert_allclose(p.T_world_base[:3, 2], [0, 0, 1])  # upright
    # A right arm's shoulder is to the right of the camera.
    assert np.dot(base - cam, T_world_camera[0, :3, 0]) > 0.1
    # The whole clip then solves, from the human-looking start configuration, clear of the camera.
    assert p.q_start is not None and p.report["start_configuration"]["camera_clearance_m"] > 0.15
    res = solve_trajectory(robot, np.linalg.inv(p.T_world_base) @ T_world_tool, valid, q_init=p.q_start)
    assert res.valid[valid].all()
    np.testing.assert_allclose(res.joints[0], p.q_start, atol=0.05)
    # Deterministic.
    again = place_base(robot, T_world_tool, valid, T_world_camera, verify_ik=False, hand="right")
    np.testing.assert_array_equal(again.T_world_base, p.T_world_base)


def test_user_fixed_base_is_kept_and_scored(robots):
    robot = robots("ur10_2f85")
    T_world_tool, T_world_camera = _clip(10)
    T = np.eye(4)
    T[:3, 3] = [5.0, 0.0, 0.0]  # far away: nothing reachable
    p = place_base(robot, T_world_tool, None, T_world_camera, PlacementSettings(T_world_base=T.tolist()))
    np.testing.assert_array_equal(p.T_world_base, T)
    assert p.report["source"] == "user"
    assert p.margin_m < 0 and p.ik_solved == 0


def test_bad_override_is_refused():
    with pytest.raises(ValueError, match="proper rotation"):
        PlacementSettings(T_world_base=(np.diag([1, 1, -1, 1])).tolist())


def test_look_cost_prefers_an_arm_away_from_the_camera(robots):
    """Of two solutions for one pose, the one that does not cross in front of the camera looks better."""
    from embodiswap.robots.camera import look_at
    from embodiswap.robots.ik import ik_solutions
    from embodiswap.robots.placement import arm_look_cost

    robot = robots("ur10_2f85")
    T_base_tool = robot.fk(np.array([[0.0, -1.2, 1.4, -1.8, -1.57, 0.0]]))[0]
    sols = ik_solutions(robot, T_base_tool)
    assert len(sols) >= 4  # a UR10 has up to 8 branches
    cam = look_at(T_base_tool[:3, 3] + [0.0, 0.0, 0.6], T_base_tool[:3, 3], up=(0, 1, 0))  # above the tool
    cost, clearance = arm_look_cost(robot, sols, np.eye(4), cam, 0.3)
    assert clearance[np.argmin(cost)] >= clearance.min()
    assert cost.min() < cost.max()


def test_base_by_ik_finds_the_candidate_ik_solves(robots):
    """The fallback when IK finds no start where the reach model pointed: the candidate base from
    which the hand's poses solve (here the one they were made from) wins over unreachable ones."""
    from embodiswap.robots.ik import numpy_chain
    from embodiswap.robots.placement import _base_by_ik

    robot = robots("panda")
    q = robot.sample_joints(8, np.random.default_rng(3), shrink=0.5)
    T_right = np.eye(4)
    T_right[:3, 3] = [0.3, -0.2, 0.0]
    targets = T_right @ numpy_chain(robot).fk(q)
    far = [np.eye(4) for _ in range(3)]
    for i, T in enumerate(far):
        T[:3, 3] = [3.0 + i, 0.0, 0.0]  # every target out of reach
    scored = [((0.05, 0.0, 0.0, 0.05), i, (T, T[:3, 3], 0.0, 0.0)) for i, T in enumerate(far + [T_right])]
    bound = np.array([robot.spec.ik.max_position_error_m, robot.spec.ik.max_orientation_error_rad])
    best, info = _base_by_ik(robot, scored, targets, bound)
    np.testing.assert_allclose(best[0], T_right)
    assert info == {"tried": 4, "frames": 6, "solved": 6}
    none, info = _base_by_ik(robot, scored[:3], targets, bound)
    assert none is None and info["solved"] == 0


def test_no_start_where_the_reach_model_points_falls_back_to_ik(robots, monkeypatch):
    import embodiswap.robots.placement as P

    robot = robots("panda")
    T_world_tool, T_world_camera = _clip(20)
    valid = np.ones(len(T_world_tool), bool)
    calls = []
    real = P._rank_starts

    def first_fails(robot_, T_world_base, *args, **kw):
        calls.append(T_world_base.copy())
        return None if len(calls) == 1 else real(robot_, T_world_base, *args, **kw)

    monkeypatch.setattr(P, "_rank_starts", first_fails)
    p = place_base(robot, T_world_tool, valid, T_world_camera, hand="right")
    assert p.report["ik_fallback"]["solved"] == p.report["ik_fallback"]["frames"] == 6
    assert len(calls) == 2 and p.q_start is not None and p.ik_solved == p.ik_checked


def test_an_arm_too_short_for_a_shoulder_stands_near_the_hand(tmp_path):
    """An arm of about 0.3 m cannot reach a hand half a metre in front of the camera from where a
    shoulder is: the base is searched near the hand instead (in front of the camera, below it)."""
    from urdf_samples import jaw_arm_urdf

    from embodiswap.robots.robot import load_robot

    (tmp_path / "short.urdf").write_text(jaw_arm_urdf("moving_jaw", spacing_m=0.06))
    robot = load_robot(tmp_path / "short.urdf")
    T_world_tool, T_world_camera = _clip(16)
    valid = np.ones(len(T_world_tool), bool)
    p = place_base(robot, T_world_tool, valid, T_world_camera, hand="right", verify_ik=False)
    assert p.report["source"] == "search near the hand"
    assert p.margin_m >= 0.0
    cam = T_world_camera[:, :3, 3].mean(0)
    assert p.T_world_base[2, 3] < cam[2] - 0.1  # still below the camera
    # a full-size arm keeps the shoulder's place
    assert place_base(load_robot("panda"), T_world_tool, valid, T_world_camera, hand="right", verify_ik=False).report["source"] == "search"


def test_search_margins_equal_the_workspace_margins(robots, monkeypatch):
    """The search measures every candidate's margin from its shoulder's place, in chunks: the same
    numbers as `Workspace.margins` of the targets in each base's frame."""
    from embodiswap.robots import placement as pl

    robot = robots("ur10_2f85")
    ws = pl.workspace(robot)
    T_world_tool, _ = _clip(30)
    rng = np.random.default_rng(0)
    poses = np.stack([pl._base_pose(rng.normal(size=3), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), y)
                      for y in rng.uniform(0, 2 * np.pi, 12)]).reshape(3, 4, 4, 4)
    want = np.array([[ws.margins(np.linalg.inv(T) @ T_world_tool).min() for T in row] for row in poses])
    np.testing.assert_allclose(pl._search_margins(ws, poses, T_world_tool), want, atol=1e-12)
    monkeypatch.setattr(pl, "SEARCH_CHUNK_ELEMENTS", 31)  # one candidate at a time
    np.testing.assert_allclose(pl._search_margins(ws, poses, T_world_tool), want, atol=1e-12)
    assert not pl._search_margins(ws, poses, T_world_tool[:0]).any()
