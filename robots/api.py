"""The robots API the pipeline calls: one import for every step from hand to composite.

    from embodiswap.robots.api import (load_robot, retarget_hand, place_base, solve_trajectory,
                                       RobotRenderer, PinholeCamera, composite)

    robot = load_robot("ur10_2f85")                        # or any URDF path; RobotSpec to override
    ret = retarget_hand(kp3d, "right", valid, robot.gripper.aperture_range_m)
    T_world_hand = T_world_camera @ ret.T_camera_hand       # (T, 4, 4)
    T_world_tool = robot.tool_from_hand(T_world_hand)       # hand frame -> tool frame (spec.T_tool_hand)
    place = place_base(robot, T_world_tool, ret.valid, T_world_camera, hand="right")
    ik = solve_trajectory(robot, np.linalg.inv(place.T_world_base) @ T_world_tool, ret.valid, q_init=place.q_start)
    with RobotRenderer(robot, PinholeCamera(K, W, H)) as r:
        rgb, depth_m, mask = r.render(ik.joints[t], ret.aperture_m[t], place.T_world_base, T_world_camera[t])
    out = composite(scene_rgb, scene_depth_m, rgb, depth_m, mask, feather_px=0)

Shapes and units: poses are (4, 4) float64 metres, `T_a_b` = b's pose in frame a; keypoints
(T, 21, 3) metres in the camera frame; joints (T, J) in `robot.joint_names` order; depth in
metres along the optical axis; cameras in the OpenCV convention (x right, y down, z forward).
"""

from embodiswap.robots.camera import PinholeCamera, look_at
from embodiswap.robots.composite import composite, feather_alpha, robot_visible
from embodiswap.robots.ik import IKResult, ik_solutions, pose_error, solve_poses, solve_trajectory
from embodiswap.robots.placement import Placement, arm_look_cost, place_base
from embodiswap.robots.render import RobotRenderer, egl_status
from embodiswap.robots.retarget import RetargetResult, SmoothingSettings, aperture, hand_frame, retarget_hand, smooth_poses
from embodiswap.robots.robot import Robot, builtin_robots, load_robot
from embodiswap.robots.spec import GripperSpec, IKSettings, PlacementSettings, RobotSpec
from embodiswap.robots.urdf import URDFError, resolve_urdf

__all__ = [
    "GripperSpec", "IKResult", "arm_look_cost", "ik_solutions", "IKSettings", "PinholeCamera", "Placement", "PlacementSettings", "RetargetResult",
    "Robot", "RobotRenderer", "RobotSpec", "SmoothingSettings", "URDFError", "aperture", "builtin_robots", "composite",
    "egl_status", "feather_alpha", "hand_frame", "load_robot", "look_at", "place_base", "pose_error", "resolve_urdf",
    "retarget_hand", "robot_visible", "smooth_poses", "solve_poses", "solve_trajectory",
]
