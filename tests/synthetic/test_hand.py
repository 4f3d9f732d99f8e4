"""The procedural hand: keypoint order, rigid bones, poses, mirror image."""

import numpy as np
import pytest

from embodiswap.robots.geometry import FINGER_BONES as BONES
from embodiswap.robots.geometry import KEYPOINT_NAMES, NUM_KEYPOINTS
from embodiswap.robots.hand import (
    POSES,
    HandShape,
    blend_poses,
    keypoints_hand_frame,
    keypoints_world,
    sample_hand_shape,
)


def test_keypoint_order_is_mano_openpose():
    assert NUM_KEYPOINTS == 21 and len(KEYPOINT_NAMES) == 21
    assert KEYPOINT_NAMES[0] == "wrist"
    assert KEYPOINT_NAMES[1:5] == ("thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip")
    for base, finger in zip((5, 9, 13, 17), ("index", "middle", "ring", "pinky")):
        assert KEYPOINT_NAMES[base : base + 4] == tuple(f"{finger}_{j}" for j in ("mcp", "pip", "dip", "tip"))
    assert len(BONES) == 15


def test_open_hand_layout():
    kp = keypoints_hand_frame(HandShape(), POSES["open"])
    # fingers point along +x from the wrist; the right thumb is on +y, the pinky on -y
    assert (kp[[8, 12, 16, 20], 0] > 0.14).all()
    assert kp[4, 1] > 0.05 and kp[20, 1] < -0.03
    # knuckles from the index (thumb side) to the pinky
    assert kp[5, 1] > kp[9, 1] > kp[13, 1] > kp[17, 1]
    # the middle fingertip reaches farthest from the wrist
    reach = np.linalg.norm(kp[[8, 12, 16, 20]], axis=1)
    assert reach.argmax() == 1


@pytest.mark.parametrize("pose", sorted(POSES))
def test_bones_are_rigid_in_every_pose(pose):
    shape = HandShape(scale=0.93)
    ref = keypoints_hand_frame(shape, POSES["open"])
    kp = keypoints_hand_frame(shape, POSES[pose])
    for a, b in BONES:
        assert np.linalg.norm(kp[b] - kp[a]) == pytest.approx(np.linalg.norm(ref[b] - ref[a]), abs=1e-12)


def test_grasps_close_the_hand():
    s = HandShape()
    open_, pinch, power = (keypoints_hand_frame(s, POSES[p]) for p in ("open", "pinch", "power"))
    assert np.linalg.norm(pinch[4] - pinch[8]) < 0.015  # thumb tip meets index tip
    assert np.linalg.norm(open_[4] - open_[8]) > 0.06
    tips = [8, 12, 16, 20]
    assert (np.linalg.norm(power[tips], axis=1) < np.linalg.norm(open_[tips], axis=1) - 0.05).all()
    half = keypoints_hand_frame(s, blend_poses({"open": 1, "power": 1}))
    d = lambda k: np.linalg.norm(k[12])  # noqa: E731
    assert d(power) < d(half) < d(open_)


def test_left_hand_is_the_mirror_image():
    rng = np.random.default_rng(0)
    right = sample_hand_shape(rng, "right")
    left = HandShape("left", right.scale, right.length_jitter, right.skin_rgb, right.sleeve_rgb, right.cuff_m)
    for pose in POSES.values():
        r, l_ = keypoints_hand_frame(right, pose), keypoints_hand_frame(left, pose)
        np.testing.assert_allclose(l_, r * np.array([1, -1, 1]), atol=1e-12)


def test_world_keypoints_follow_the_hand_pose():
    s = HandShape()
    a = POSES["pinch"]
    c, si = np.cos(0.7), np.sin(0.7)
    T = np.eye(4)
    T[:3, :3] = [[c, -si, 0], [si, c, 0], [0, 0, 1]]
    T[:3, 3] = [0.1, -0.2, 0.8]
    kp = keypoints_world(s, a, T)
    np.testing.assert_allclose(kp, keypoints_hand_frame(s, a) @ T[:3, :3].T + T[:3, 3])
    batch = keypoints_world(s, np.stack([a, a]), np.stack([T, np.eye(4)]))
    np.testing.assert_allclose(batch[0], kp)


def test_sampled_hands_vary():
    rng = np.random.default_rng(1)
    shapes = [sample_hand_shape(rng) for _ in range(20)]
    assert len({s.skin_rgb for s in shapes}) == 20 and len({s.sleeve_rgb for s in shapes}) == 20
    scales = [s.scale for s in shapes]
    assert min(scales) < 0.92 and max(scales) > 1.0
    with pytest.raises(ValueError, match="side"):
        HandShape(side="middle")
    with pytest.raises(KeyError, match="known"):
        blend_poses({"fist": 1.0})
