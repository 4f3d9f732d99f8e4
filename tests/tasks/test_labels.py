"""Labels against poses composed by hand (pure; no storage)."""

import numpy as np

from embodiswap.robots.geometry import apply_label, rot_axis
from embodiswap.tasks.labels import REASONS, compute_labels, lookahead_frames


def _pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_label_is_the_future_pose_in_the_current_frame():
    rng = np.random.default_rng(0)
    T = 8
    poses = np.stack([_pose(rot_axis(rng.normal(size=3), rng.uniform(0, 2)), rng.normal(size=3)) for _ in range(T)])
    rel, valid, reason = compute_labels(poses, np.ones(T, bool), np.ones(T, bool), k=3)
    assert valid.tolist() == [True] * 5 + [False] * 3
    assert all(REASONS[r] == "future beyond the clip" for r in reason[5:])
    for n in range(5):
        # composed by hand: the future pose seen from the current gripper
        expected = np.linalg.inv(poses[n]) @ poses[n + 3]
        np.testing.assert_allclose(rel[n, :3], expected[:3, 3], atol=1e-5)
        np.testing.assert_allclose(rel[n, 3:6], expected[:3, 0], atol=1e-5)
        np.testing.assert_allclose(rel[n, 6:9], expected[:3, 1], atol=1e-5)
        # applying the label to the current pose gives the future pose
        np.testing.assert_allclose(apply_label(poses[n], rel[n].astype(np.float64)), poses[n + 3], atol=1e-5)


def test_invalid_hand_or_ik_marks_both_ends():
    T = 6
    poses = np.repeat(np.eye(4)[None], T, axis=0)
    hand = np.array([1, 1, 0, 1, 1, 1], bool)
    ik = np.array([1, 1, 1, 1, 0, 1], bool)
    rel, valid, reason = compute_labels(poses, hand, ik, k=2)
    # n=0 -> m=2 has no hand; n=2 has no hand; n=2 -> m=4 IK invalid; n=4 IK invalid; n>=4 beyond
    assert [REASONS[r] for r in reason] == [
        "no hand in the future", "ok", "no hand now", "ok", "future beyond the clip", "future beyond the clip"]
    assert valid.tolist() == [False, True, False, True, False, False]
    np.testing.assert_allclose(rel[1], [0, 0, 0, 1, 0, 0, 0, 1, 0])


def test_lookahead_per_action():
    table = {"open": 0.2, "pour": 0.5}
    assert lookahead_frames("open", 30, table) == 6
    assert lookahead_frames("pour", 30, table) == 15
    assert lookahead_frames("open", 2, table) == 1


def test_start_point_is_the_first_labelled_gripper_position_seen_from_each_frame():
    from embodiswap.tasks.labels import start_point

    rng = np.random.default_rng(3)
    T = 6
    grippers = np.stack([_pose(rot_axis(rng.normal(size=3), rng.uniform(0, 2)), rng.normal(size=3)) for _ in range(T)])
    cameras = np.stack([_pose(rot_axis(rng.normal(size=3), rng.uniform(0, 2)), rng.normal(size=3)) for _ in range(T)])
    valid = np.array([0, 0, 1, 1, 0, 1], bool)
    start, frame = start_point(grippers, valid, np.linalg.inv(cameras))
    assert frame == 2 and start.shape == (T, 3) and start.dtype == np.float32
    for t in range(T):  # composed by hand: the world point of frame 2 seen from camera t
        np.testing.assert_allclose(start[t], (np.linalg.inv(cameras[t]) @ grippers[2][:, 3])[:3], atol=1e-5)
    none, frame = start_point(grippers, np.zeros(T, bool), np.linalg.inv(cameras))
    assert frame is None and not none.any()


def test_a_frame_with_the_robot_at_the_camera_gets_no_label_of_its_own():
    """`at_camera` refuses the label of that frame (its composite is no input), not of the frames
    whose future it is; other reasons come first."""
    T = 6
    poses = np.repeat(np.eye(4)[None], T, axis=0)
    ok = np.ones(T, bool)
    at = np.array([0, 1, 0, 1, 0, 0], bool)
    hand = np.array([1, 1, 1, 0, 1, 1], bool)
    rel, valid, reason = compute_labels(poses, hand, ok, k=2, at_camera=at)
    assert [REASONS[r] for r in reason] == [
        "ok", "no hand in the future", "ok", "no hand now", "future beyond the clip", "future beyond the clip"]
    rel, valid, reason = compute_labels(poses, ok, ok, k=2, at_camera=at)
    assert [REASONS[r] for r in reason[:4]] == ["ok", "robot at the camera now", "ok", "robot at the camera now"]
    assert valid.tolist() == [True, False, True, False, False, False]


def test_nearest_robot_depth():
    from embodiswap.tasks.blend import nearest_robot_depth

    depth = np.full((3, 4, 5), np.inf, np.float32)
    mask = np.zeros((3, 4, 5), bool)
    depth[0, 1, 2], mask[0, 1, 2] = 0.03, True
    depth[0, 2, 2], mask[0, 2, 2] = 0.5, True
    depth[1, 0, 0] = 0.01  # a depth with no robot pixel is not the robot's
    depth[2, 3, 4], mask[2, 3, 4] = 1.25, True
    np.testing.assert_allclose(nearest_robot_depth(depth, mask), [0.03, np.inf, 1.25], rtol=1e-6)
