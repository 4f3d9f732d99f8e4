"""The render step draws no failed IK solution: such frames hold the nearest valid frame's joints."""

import numpy as np

from embodiswap.tasks.render import hold_valid_joints


def test_failed_frames_hold_the_nearest_valid_joints():
    joints = np.arange(7, dtype=float)[:, None] * np.ones((1, 6))
    joints[3] = 99.0  # a failed solve: a wild branch
    valid = np.array([False, True, True, False, False, True, False])
    held = hold_valid_joints(joints, valid)
    # frame 0 -> 1; 3 -> 2 (nearer than 5); 4 -> 5; 6 -> 5; valid frames keep their own
    np.testing.assert_array_equal(held[:, 0], [1, 1, 2, 2, 5, 5, 5])
    assert not (held == 99.0).any()


def test_no_valid_frame_draws_no_robot():
    assert hold_valid_joints(np.zeros((4, 6)), np.zeros(4, bool)) is None
