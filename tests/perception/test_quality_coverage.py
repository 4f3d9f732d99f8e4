"""Quality's robot-over-actor coverage and camera error (pure functions)."""

import numpy as np

from embodiswap.robots.geometry import rot_axis
from embodiswap.tasks.quality import camera_errors, coverage_stats


def test_coverage_and_area_ratio_are_medians_over_counted_frames():
    actor = np.zeros((3, 10, 10), bool)
    robot = np.zeros_like(actor)
    actor[:, :, :4] = True  # 40 pixels
    robot[0, :, :2] = True  # covers half, half the area
    robot[1, :, :8] = True  # covers all, twice the area
    robot[2] = True  # not counted
    out = coverage_stats(robot, actor, np.array([True, True, False]))
    assert out == {"robot_actor_coverage": 0.75, "robot_actor_area_ratio": 1.25, "coverage_frames": 2,
                   "robot_actor_oversize_frames": []}
    none = coverage_stats(robot, np.zeros_like(actor), np.ones(3, bool))
    assert none["robot_actor_coverage"] is None and none["coverage_frames"] == 0
    # frame 2 counted, its arm only 20 pixels: the robot is 5 times its area, over the oversize
    # ratio, which the medians hide
    actor[2, :, 2:4] = False
    out = coverage_stats(robot, actor, np.ones(3, bool))
    assert out["robot_actor_area_ratio"] == 2.0 and out["robot_actor_oversize_frames"] == [2]


def test_oversize_frames_are_those_over_the_ratio():
    from embodiswap.tasks.quality import OVERSIZE_RATIO, coverage_from_counts

    act = np.array([100, 100, 100, 0])
    area = np.array([100, OVERSIZE_RATIO * 100, OVERSIZE_RATIO * 100 + 1, 900])  # the last frame has no arm
    out = coverage_from_counts(act, np.minimum(act, area), area, np.ones(4, bool))
    assert out["robot_actor_oversize_frames"] == [2] and out["coverage_frames"] == 3


def test_camera_error_is_relative_to_the_first_frame():
    T = 5
    true = np.tile(np.eye(4), (T, 1, 1))
    for t in range(T):
        true[t, :3, :3] = rot_axis([0, 1, 0], np.deg2rad(5.0 * t))
        true[t, :3, 3] = [0.01 * t, 0, 0]
    world = np.eye(4)
    world[:3, :3] = rot_axis([1, 0, 0], 0.7)
    world[:3, 3] = [3, 2, 1]
    est = world @ true  # another world frame, the same motion
    e = camera_errors(est, true)
    assert e["camera_rot_err_deg"] < 1e-6 and e["camera_trans_err_mm"] < 1e-6
    assert abs(e["camera_true_rotation_max_deg"] - 20.0) < 1e-6
    still = camera_errors(np.tile(np.eye(4), (T, 1, 1)), true)
    assert abs(still["camera_rot_err_max_deg"] - 20.0) < 1e-6
