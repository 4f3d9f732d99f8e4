"""Placement's image term: the robot's projected silhouette against the human arm it replaces."""

import numpy as np
import pytest
from embodiswap.robots import placement as pl


def _scene(robot):
    """A camera 45 degrees down, a base behind/right/below it, a tool pose in front of the camera."""
    from embodiswap.models.camera.base import level_world_pose

    T_wc = level_world_pose(45.0)
    T_wb = np.eye(4)
    T_wb[:3, 3] = T_wc[:3, 3] + [0.3, -0.3, -0.6]
    T_ct = np.eye(4)
    T_ct[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    T_ct[:3, 3] = [0.05, 0.1, 0.45]
    return T_wc, T_wb, T_wc @ T_ct


def test_coverage_terms_and_dice_cost():
    a = np.zeros((3, 10, 10), bool)
    a[:, 2:6, 2:6] = True  # 16 cells
    r = np.zeros_like(a)
    r[0] = a[0]  # exactly the arm
    r[1, 6:, 6:] = True  # disjoint
    r[2, :8, :8] = True  # covers all, 4x the area
    cov, ratio = pl.coverage_terms(r, a)
    np.testing.assert_allclose(cov, [1.0, 0.0, 1.0])
    np.testing.assert_allclose(ratio, [1.0, 1.0, 4.0])
    cost = pl.image_cost(cov, ratio)
    assert cost[0] == pytest.approx(0.0) and cost[1] == pytest.approx(pl.IMAGE_WEIGHT)
    assert 0.0 < cost[2] < cost[1]  # covering with a too large robot beats missing the arm, but costs
    empty = pl.coverage_terms(r[:1], np.zeros_like(a[:1]))
    assert empty[0][0] == 1.0 and empty[1][0] == 0.0  # nothing to cover


def test_area_hinge_tips_a_too_large_robot():
    """Above AREA_LIMIT the image term grows with the area: of two bases measured on the spray-bottle
    clip's grid (0.844 coverage at 1.744 times the arm's area, 0.662 at 1.239), Dice alone prefers the
    larger robot, the hinge the one inside the goal; the hinge is capped, within IMAGE_TERM_MAX."""
    cov, ratio = np.array([0.844, 0.662]), np.array([1.744, 1.239])
    dice = pl.IMAGE_WEIGHT * (1.0 - 2.0 * cov / (1.0 + ratio))
    assert dice[0] < dice[1]
    cost = pl.image_cost(cov, ratio)
    assert cost[0] > cost[1]
    assert cost[1] == pytest.approx(dice[1])  # at or under the limit: Dice alone
    near = pl.image_cost(np.zeros(2), np.array([pl.AREA_LIMIT + pl.AREA_EXCESS_CAP, 1e6]))
    assert near[1] <= pl.IMAGE_TERM_MAX and near[1] - near[0] < 1e-3 * pl.IMAGE_WEIGHT


def test_silhouette_is_where_the_robot_is(robots):
    """The projected silhouette contains the projected tool and shrinks as the camera backs away."""
    robot = robots("ur10_2f85")
    model = pl.silhouette_model(robot)
    assert model is not None and len(model.points) >= robot.dof
    assert set(model.anchors) <= set(robot.chain.get_link_names()) | {robot.base_link}
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    view = pl.image_view(K, (640, 480))
    assert view.size == (pl.GRID_WIDTH, pl.GRID_WIDTH * 3 // 4)
    T_wc, T_wb, T_wt = _scene(robot)
    from embodiswap.robots.ik import ik_solutions

    q = ik_solutions(robot, np.linalg.inv(T_wb) @ T_wt)[:1]
    m = pl.robot_masks(robot, q, T_wb, T_wc, view)[0]
    # the wrist flange (the last arm link's origin; the tool point itself lies between the open fingers)
    p_flange = (np.linalg.inv(T_wc) @ T_wb @ pl._fk_link(robot, q, robot.arm_joints[-1].child)[0])[:3, 3]
    u = pl._project(view.K, p_flange)
    x, y = int(u[0]), int(u[1])
    assert m[y - 1:y + 2, x - 1:x + 2].all()
    # the same arm seen from 2 m further back covers less of the image
    T_far = T_wc.copy()
    T_far[:3, 3] -= 2.0 * T_wc[:3, 2]
    far = pl.robot_masks(robot, q, T_wb, T_far, view)[0]
    assert 0 < far.sum() < m.sum()
    # a camera inside the arm's reach, looking along the forearm: a link passes the near plane and
    # is clipped there, not dropped (it fills much of the image)
    T_in = T_wt @ np.diag([1.0, -1.0, -1.0, 1.0])  # at the tool, looking back along it
    T_in[:3, 3] -= 0.02 * T_in[:3, 2]
    inside = pl.robot_masks(robot, q, T_wb, T_in, view)[0]
    assert inside.mean() > 0.5


def test_parts_off_the_grid_are_skipped_without_changing_a_cell(robots, monkeypatch):
    """robot_masks skips a part whose vertices all lie beyond one edge of the grid and draws the
    arm's parts for every frame at once: the masks are those of drawing every part of every frame,
    for random arms seen from random cameras (some looking away, some at the arm from inside its
    reach) with the gripper at many openings."""
    robot = robots("ur10_2f85")
    rng = np.random.default_rng(3)
    q = robot.sample_joints(60, rng)
    cams = []
    for _ in range(len(q)):
        c = rng.normal(size=3)
        c *= rng.uniform(0.2, 2.0) / np.linalg.norm(c)
        z = -c / np.linalg.norm(c) + rng.normal(scale=0.5, size=3)
        z /= np.linalg.norm(z)
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = np.stack([x, np.cross(z, x), z], axis=1), c
        cams.append(T)
    view = pl.image_view(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), (640, 480))
    aperture = rng.uniform(0.0, 0.085, len(q))
    fast = pl.robot_masks(robot, q, np.eye(4), np.array(cams), view, aperture)
    monkeypatch.setattr(pl, "OFF_GRID_CELLS", 10**9)  # nothing is off the grid by that much
    every = np.stack([pl.robot_masks(robot, q[i:i + 1], np.eye(4), cams[i], view, aperture[i])[0] for i in range(len(q))])
    assert 10 < fast.any(axis=(1, 2)).sum() < len(q)  # some frames see the arm, some do not
    np.testing.assert_array_equal(fast, every)


def test_human_arm_model_runs_from_the_hand_towards_the_shoulder():
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    view = pl.image_view(K, (640, 480))
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.05, 0.45]
    right, left = pl.human_arm_masks(T[None], "right", view)[0], pl.human_arm_masks(T[None], "left", view)[0]
    w, h = view.size
    assert right[h // 2 + 2, w // 2] and left[h // 2 + 2, w // 2]  # the hand
    assert right[h - 1, w // 2:].any() and not right[h - 1, : w // 4].any()  # a right forearm leaves bottom right
    assert left[h - 1, : w // 2].any() and not left[h - 1, 3 * w // 4:].any()
    nothing = pl.human_arm_masks(np.full((1, 4, 4), np.nan), "right", view)
    assert not nothing.any()


def test_start_configuration_follows_the_actor_mask(robots):
    """Given an actor mask drawn by one IK branch, the start configuration picks a branch that covers it."""
    from embodiswap.robots.ik import ik_solutions, solve_trajectory

    robot = robots("ur10_2f85")
    T_wc, T_wb, T_wt = _scene(robot)
    n = 6
    T_world_camera = np.repeat(T_wc[None], n, axis=0)
    T_world_tool = np.repeat(T_wt[None], n, axis=0)
    for t in range(n):
        T_world_tool[t, :3, 3] += T_wc[:3, :3] @ [0.01 * t, 0.0, 0.0]
    valid = np.ones(n, bool)
    sols = ik_solutions(robot, np.linalg.inv(T_wb) @ T_world_tool[0])
    assert len(sols) >= 4
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    view = pl.image_view(K, (640, 480))
    settings = robot.spec.placement
    plain, _ = pl.start_configuration(robot, T_wb, T_world_tool, valid, T_world_camera, settings, hand="right")
    # the actor is the silhouette of the next-best-looking branch whose silhouette differs from the
    # plain choice's (a branch right in front of the camera would lose on clearance whatever it covers)
    cost, _ = pl.arm_look_cost(robot, sols, T_wb, T_world_camera[0], settings.camera_clearance_m, "right")
    sil = pl.robot_masks(robot, sols, T_wb, T_world_camera[0], view)
    sil_plain = pl.robot_masks(robot, plain[None], T_wb, T_world_camera[0], view)[0]
    iou = (sil & sil_plain).sum(axis=(1, 2)) / (sil | sil_plain).sum(axis=(1, 2))
    other = sols[min(np.flatnonzero(iou < 0.6), key=lambda k: cost[k])]
    traj = solve_trajectory(robot, np.linalg.inv(T_wb) @ T_world_tool, valid, q_init=other)
    actor_px = np.repeat(np.repeat(pl.robot_masks(robot, traj.joints, T_wb, T_world_camera, view), 4, axis=1), 4, axis=2)
    view_mask = pl.image_view(K, (640, 480), actor_px)
    q, info = pl.start_configuration(robot, T_wb, T_world_tool, valid, T_world_camera, settings, hand="right",
                                     candidates=len(sols), view=view_mask)
    assert info["image_actor"] == "mask"
    chosen = pl.robot_masks(robot, q[None], T_wb, T_world_camera[0], view)
    cov, ratio = pl.coverage_terms(chosen, view_mask.actor[:1])
    assert cov[0] > 0.9 and ratio[0] < 1.2
    assert info["image_coverage"] > 0.9
    plain_cov, _ = pl.coverage_terms(sil_plain[None], view_mask.actor[:1])
    assert plain_cov[0] < 0.8  # without the image term the other branch was chosen


def test_image_term_on_another_urdf(robots):
    """Any robot with visual meshes gets a silhouette, and placement with K reports its coverage."""
    robot = robots("panda")
    model = pl.silhouette_model(robot)
    assert model is not None and {robot.base_link, robot.arm_joints[-1].child} <= set(model.anchors)
    T_wc, _, T_wt = _scene(robot)
    n = 4
    T_world_camera = np.repeat(T_wc[None], n, axis=0)
    T_world_tool = np.repeat(T_wt[None], n, axis=0)
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    p = pl.place_base(robot, T_world_tool, None, T_world_camera, hand="right", K=K, image_size=(640, 480))
    info = p.report["start_configuration"]
    assert info["image_actor"] == "model" and 0.0 <= info["image_coverage"] <= 1.0
    plain = pl.place_base(robot, T_world_tool, None, T_world_camera, hand="right")
    assert "image_coverage" not in plain.report["start_configuration"]  # without K: as before
