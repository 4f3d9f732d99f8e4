"""Hand keypoints to composite, end to end on a synthetic clip: the gripper lands where the hand was."""

import numpy as np
from hand_samples import right_hand_keypoints

from embodiswap.robots import api


def test_hand_to_composite(robots):
    robot = robots("ur10_2f85")
    n = 8
    cam = api.PinholeCamera(np.array([[150.0, 0, 80], [0, 150.0, 60], [0, 0, 1]]), 160, 120)
    T_world_camera = np.stack([api.look_at([0.0, 0.0, 1.4], [0.0, 0.6, 0.7])] * n)
    # A right hand 0.45 m in front of the camera, palm facing away from it, drifting sideways.
    kp0 = right_hand_keypoints()
    kps = []
    for t in range(n):
        R = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float)  # fingers up the image, palm towards +z
        kps.append(kp0 @ R.T + [0.01 * t - 0.04, 0.05, 0.45])
    kps = np.stack(kps)
    ret = api.retarget_hand(kps, "right", aperture_range_m=robot.gripper.aperture_range_m)
    T_world_hand = T_world_camera @ ret.T_camera_hand
    T_world_tool = robot.tool_from_hand(T_world_hand)
    place = api.place_base(robot, T_world_tool, ret.valid, T_world_camera, hand="right")
    ik = api.solve_trajectory(robot, np.linalg.inv(place.T_world_base) @ T_world_tool, ret.valid, q_init=place.q_start)
    assert ik.valid.all(), ik.reason
    scene_rgb = np.full((120, 160, 3), 90, np.uint8)
    scene_depth = np.full((120, 160), 3.0, np.float32)
    with api.RobotRenderer(robot, cam) as rr:
        for t in range(n):
            rgb, depth, mask = rr.render(ik.joints[t], ret.aperture_m[t], place.T_world_base, T_world_camera[t])
            out = api.composite(scene_rgb, scene_depth, rgb, depth, mask)
            assert mask.sum() > 200
            # The tool frame sits where the robot spec puts it relative to the hand (T_tool_hand) ...
            T_world_tcp = place.T_world_base @ robot.fk(ik.joints[t])[0]
            np.testing.assert_allclose(T_world_tcp, robot.tool_from_hand(T_world_hand[t]), atol=2e-3)
            np.testing.assert_allclose(T_world_tcp @ robot.T_tool_hand, T_world_hand[t], atol=2e-3)
            # ... and the render shows gripper there: robot pixels within 6 px of the palm centre's projection.
            uv = cam.project(ret.T_camera_hand[t, :3, 3])
            ys, xs = np.nonzero(mask)
            assert np.min(np.hypot(xs - uv[0], ys - uv[1])) < 6
            assert (out[mask] == rgb[mask]).all() and (out[~mask] == 90).all()
