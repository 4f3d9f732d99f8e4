"""Compositing by nearer depth: occluders hide the robot; separate renders equal one joint render."""

import numpy as np
import pytest

from embodiswap.robots.camera import PinholeCamera, look_at, render
from embodiswap.robots.composite import composite, feather_alpha, robot_visible
from embodiswap.robots.render import RobotRenderer


def _add_box(pb, client, centre, half, rgba):
    vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
    return pb.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, basePosition=centre, physicsClientId=client)


@pytest.fixture(scope="module")
def scene(robots):
    """A UR10 render, a box between it and the camera, alone and together."""
    robot = robots("ur10_2f85")
    cam = PinholeCamera(np.array([[300.0, 0, 170], [0, 280.0, 115], [0, 0, 1]]), 320, 240)
    T_world_camera = look_at([1.3, 1.0, 1.0], [0.1, 0.1, 0.45])
    q = np.array([0.3, -1.3, 1.4, -1.0, -1.57, 0.0])
    boxes = [([0.8, 0.62, 0.8], [0.05, 0.05, 0.12], [0.2, 0.7, 0.3, 1]),  # in front of the arm
             ([-0.6, -0.5, 0.2], [0.5, 0.5, 0.2], [0.6, 0.4, 0.3, 1])]  # behind it
    with RobotRenderer(robot, cam) as rr:
        r_rgb, r_depth, r_mask = rr.render(q, 0.05, np.eye(4), T_world_camera)
        for b in boxes:
            _add_box(rr.pb, rr.client, *b)
        j_rgb, j_depth, _ = render(rr.client, cam, T_world_camera)
        pb = rr.pb
        c2 = pb.connect(pb.DIRECT)
        for b in boxes:
            _add_box(pb, c2, *b)
        s_rgb, s_depth, s_seg = render(c2, cam, T_world_camera)
        pb.disconnect(c2)
    return dict(r=(r_rgb, r_depth, r_mask), j=(j_rgb, j_depth), s=(s_rgb, s_depth, s_seg))


def test_separate_renders_equal_joint_render(scene):
    r_rgb, r_depth, r_mask = scene["r"]
    s_rgb, s_depth, _ = scene["s"]
    out = composite(s_rgb, s_depth, r_rgb, r_depth, r_mask)
    assert np.array_equal(out, scene["j"][0])


def test_object_in_front_hides_the_robot(scene):
    r_rgb, r_depth, r_mask = scene["r"]
    s_rgb, s_depth, s_seg = scene["s"]
    vis = robot_visible(s_depth, r_depth, r_mask)
    hidden = r_mask & ~vis
    assert hidden.sum() > 200, "the front box must cover part of the robot"
    assert vis.sum() > 1000
    # Hidden robot pixels show the box; behind-box pixels show the robot.
    out = composite(s_rgb, s_depth, r_rgb, r_depth, r_mask)
    assert np.array_equal(out[hidden], s_rgb[hidden])
    assert np.array_equal(out[vis], r_rgb[vis])
    assert (s_seg[vis] >= 0).any(), "part of the robot is in front of the back box"


def test_invalid_scene_depth_counts_as_far():
    scene_rgb = np.zeros((4, 4, 3), np.uint8)
    robot_rgb = np.full((4, 4, 3), 200, np.uint8)
    mask = np.ones((4, 4), bool)
    depth = np.full((4, 4), 1.0, np.float32)
    sd = np.array([[np.nan, 0.0, -1.0, np.inf]] * 4, np.float32)
    assert composite(scene_rgb, sd, robot_rgb, depth, mask).min() == 200


def test_feathering_softens_only_the_edge():
    vis = np.zeros((40, 40), bool)
    vis[10:30, 10:30] = True
    a = feather_alpha(vis, 4)
    assert a[20, 20] == 1.0 and a[~vis].max() == 0.0
    assert 0.0 < a[10, 20] < 1.0  # edge pixel is partly scene
    scene_rgb = np.zeros((40, 40, 3), np.uint8)
    robot_rgb = np.full((40, 40, 3), 255, np.uint8)
    depth = np.where(vis, 1.0, np.inf).astype(np.float32)
    out = composite(scene_rgb, np.full((40, 40), 2.0, np.float32), robot_rgb, depth, vis, feather_px=4)
    assert out[20, 20, 0] == 255 and out[0, 0, 0] == 0 and 0 < out[10, 20, 0] < 255
    hard = composite(scene_rgb, np.full((40, 40), 2.0, np.float32), robot_rgb, depth, vis)
    assert np.array_equal(hard[..., 0] > 0, vis)
