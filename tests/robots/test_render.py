"""Rendering from K: a link origin lands on its K projection, depth is metric, gripper joints move."""

import numpy as np
import pytest

from embodiswap.robots.camera import PinholeCamera, look_at
from embodiswap.robots.render import RobotRenderer, egl_status
from embodiswap.robots.robot import load_robot

RENDERERS = ["tiny"] + (["egl"] if egl_status().available else [])
# Non-square pixels and a principal point well off the image centre.
K = np.array([[610.0, 0.0, 352.5], [0.0, 455.0, 207.25], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def sphere_arm(fixtures):
    return load_robot(fixtures / "sphere_arm.urdf", tool_link="ball")


def _ray_sphere_depth(cam, uv, centre_cam, radius):
    """Depth (along the optical axis) of the first hit of pixel uv's ray with the sphere."""
    d = np.array([(uv[0] - cam.K[0, 2]) / cam.K[0, 0], (uv[1] - cam.K[1, 2]) / cam.K[1, 1], 1.0])
    a, b, c = d @ d, -2 * d @ centre_cam, centre_cam @ centre_cam - radius**2
    return (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)


@pytest.mark.parametrize("renderer", RENDERERS)
def test_link_origin_projects_where_rendered(sphere_arm, renderer):
    cam = PinholeCamera(K, 640, 480)
    T_world_camera = look_at([1.2, -0.9, 0.9], [0.2, 0.0, 0.35])
    T_world_base = np.eye(4)
    T_world_base[:3, 3] = [0.05, -0.02, 0.01]
    with RobotRenderer(sphere_arm, cam, renderer=renderer) as rr:
        for q in ([0.0, 0.0], [0.5, -0.4], [-0.7, 0.6], [1.2, 0.2]):
            rgb, depth, mask = rr.render(np.array(q), 0.0, T_world_base, T_world_camera)
            # The ball's centre from our FK (pytorch-kinematics), not from PyBullet.
            p_world = (T_world_base @ sphere_arm.fk(np.array(q))[0])[:3, 3]
            np.testing.assert_allclose(rr.link_origin_world(np.array(q), 0.0, T_world_base, "ball"), p_world, atol=1e-6)
            p_cam = (np.linalg.inv(T_world_camera) @ np.append(p_world, 1.0))[:3]
            uv_k = cam.project(p_cam)
            ys, xs = np.nonzero(mask)
            assert len(xs) > 300, "the ball must be well visible"
            uv_render = np.array([xs.mean(), ys.mean()])  # pixel centres are at integer coordinates
            # Non-square pixels: the ball is fx/fy times wider than high, in pixels.
            ratio = (xs.max() - xs.min() + 1) / (ys.max() - ys.min() + 1)
            assert ratio == pytest.approx(K[0, 0] / K[1, 1], rel=0.06)
            assert np.linalg.norm(uv_render - uv_k) < 0.5, (q, uv_render, uv_k)
            u, v = np.round(uv_k).astype(int)
            expected = _ray_sphere_depth(cam, (u, v), p_cam, 0.05)
            assert abs(depth[v, u] - expected) < 2e-3, (depth[v, u], expected)
            assert abs(depth[v, u] - (p_cam[2] - 0.05)) < 3e-3  # ~ the origin's z minus the radius
            assert np.all(np.isinf(depth[~mask])) and np.all(rgb[~mask] == 0)


@pytest.mark.parametrize("renderer", RENDERERS)
def test_principal_point_moves_the_image(sphere_arm, renderer):
    """Shifting cx, cy by (40, -25) px shifts the render by exactly that."""
    T_world_camera = look_at([1.2, -0.9, 0.9], [0.2, 0.0, 0.35])
    K2 = K.copy()
    K2[0, 2] += 40
    K2[1, 2] -= 25
    cents = []
    for k in (K, K2):
        with RobotRenderer(sphere_arm, PinholeCamera(k, 640, 480), renderer=renderer) as rr:
            _, _, mask = rr.render(np.array([0.3, 0.1]), 0.0, np.eye(4), T_world_camera)
        ys, xs = np.nonzero(mask)
        cents.append([xs.mean(), ys.mean()])
    np.testing.assert_allclose(np.subtract(cents[1], cents[0]), [40, -25], atol=0.3)


def test_aperture_drives_finger_and_mimic_joints(robots):
    robot = robots("ur10_2f85")
    cam = PinholeCamera.from_fov(320, 240, 30.0)
    q = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
    T_base_tcp = robot.fk(q)[0]
    # Look at the gripper from 0.5 m along its closing (x) axis side.
    eye = T_base_tcp[:3, 3] + 0.5 * T_base_tcp[:3, 1]
    T_world_camera = look_at(eye, T_base_tcp[:3, 3])
    with RobotRenderer(robot, cam) as rr:
        pb = rr.pb
        masks = {}
        for a in (0.09, 0.01):
            _, _, mask, link = rr.render(q, a, np.eye(4), T_world_camera, return_links=True)
            masks[a] = mask
            values = robot.gripper_joint_values(a)
            for name, v in values.items():
                got = pb.getJointState(rr.body, rr.joint_index[name], physicsClientId=rr.client)[0]
                assert got == pytest.approx(v)
            assert values["right_outer_knuckle_joint"] == pytest.approx(values["finger_joint"])
            assert values["left_inner_finger_joint"] == pytest.approx(-values["finger_joint"])
            names = {rr.link_names[i] for i in np.unique(link[link >= 0])}
            assert {"left_inner_finger_pad", "right_inner_finger_pad"} & names
    # Open and closed grippers look different.
    assert (masks[0.09] != masks[0.01]).sum() > 100


def test_three_finger_gripper_follows_the_aperture(fixtures):
    """A three-finger hand: all three knuckles (and their mimic tips) close together with the aperture."""
    from embodiswap.robots.spec import GripperSpec, RobotSpec

    robot = load_robot(fixtures / "three_finger.urdf", RobotSpec(gripper=GripperSpec(kind="three-finger")))
    assert robot.tool_link == "palm" and robot.gripper.kind == "three-finger"
    assert robot.gripper_joints == ["finger_0_knuckle", "finger_1_knuckle", "finger_2_knuckle"]
    lo, hi = robot.gripper.aperture_range_m
    assert 0 <= lo < hi
    open_, closed = robot.gripper_joint_values(hi), robot.gripper_joint_values(lo)
    for i in range(3):
        assert open_[f"finger_{i}_knuckle"] != closed[f"finger_{i}_knuckle"]
        assert closed[f"finger_{i}_tip_joint"] == pytest.approx(0.8 * closed[f"finger_{i}_knuckle"])
    cam = PinholeCamera.from_fov(200, 150, 40.0)
    T_world_camera = look_at([0.6, 0.4, 0.7], [0.0, 0.0, 0.45])
    with RobotRenderer(robot, cam) as rr:
        masks = [rr.render(np.zeros(3), a, np.eye(4), T_world_camera, return_links=True)[3] for a in (hi, lo)]
    for i in range(3):
        tip = rr.link_names.index(f"finger_{i}_tip")
        assert (masks[0] == tip).sum() > 5 and not np.array_equal(masks[0] == tip, masks[1] == tip)


def test_base_with_offset_inertia_is_placed_by_its_link_frame(fixtures, tmp_path):
    """PyBullet positions a body by its base's centre of mass; the renderer and IK use the URDF frame."""
    from embodiswap.robots.ik import _solver

    text = (fixtures / "sphere_arm.urdf").read_text().replace('filename="meshes/', f'filename="{fixtures}/meshes/')
    text = text.replace('<link name="base"/>', '<link name="base"><inertial><origin xyz="0.1 0.2 0.3" rpy="0.3 0 0"/>'
                        '<mass value="2"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>')
    (tmp_path / "a.urdf").write_text(text)
    robot = load_robot(tmp_path / "a.urdf", tool_link="ball")
    T = np.eye(4)
    T[:3, 3] = [0.5, -0.3, 0.2]
    T[:2, :2] = [[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]]
    q = np.array([0.4, 0.3])
    with RobotRenderer(robot, PinholeCamera.from_fov(64, 48, 60)) as rr:
        np.testing.assert_allclose(rr.link_origin_world(q, 0.0, T, "ball"), (T @ robot.fk(q)[0])[:3, 3], atol=1e-6)
    np.testing.assert_allclose(_solver(robot).tool_pose(q), robot.fk(q)[0], atol=1e-6)
