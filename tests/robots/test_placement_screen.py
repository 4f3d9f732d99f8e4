"""Placement with the image term: the gripper drawn at its opening, and the base screen finding a base
whose arm covers the actor where the human-like start base's arm does not."""

import numpy as np
from embodiswap.robots import placement as pl

K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])


def _clip(n=6):
    """A camera 45 degrees down and a palm-down hand 45 cm ahead moving right (tool poses for `robot`)."""
    from embodiswap.models.camera.base import level_world_pose

    T_wc = np.repeat(level_world_pose(45.0)[None], n, axis=0)
    T_ch = np.repeat(np.eye(4)[None], n, axis=0)
    for t in range(n):
        T_ch[t, :3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
        T_ch[t, :3, 3] = [0.02 * t, 0.1, 0.45]
    return T_wc, T_wc @ T_ch


def test_gripper_silhouette_follows_the_aperture(robots):
    """The silhouette's fingers are posed at the given opening, as the renderer draws them."""
    from embodiswap.robots.camera import PinholeCamera
    from embodiswap.robots.ik import ik_solutions
    from embodiswap.robots.render import RobotRenderer

    robot = robots("ur10_2f85")
    T_wc, T_wh = _clip(1)
    T_wt = robot.tool_from_hand(T_wh)
    T_wb = np.eye(4)
    T_wb[:3, 3] = T_wc[0, :3, 3] + [0.3, -0.3, -0.6]
    q = ik_solutions(robot, np.linalg.inv(T_wb) @ T_wt[0])[:1]
    # close up on the gripper: a camera 25 cm in front of the tool, looking at it
    T_cam = T_wt[0] @ np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0.25], [0, 0, 0, 1]])
    view = pl.image_view(K, (640, 480), width=320)
    lo, hi = robot.gripper.aperture_range_m
    sil, drawn = {}, {}
    with RobotRenderer(robot, PinholeCamera(K, 640, 480), renderer="tiny") as rr:
        for ap in (lo, hi):
            sil[ap] = pl.robot_masks(robot, q, T_wb, T_cam, view, ap)[0]
            drawn[ap] = pl.grid_masks(rr.render(q[0], ap, T_wb, T_cam)[2][None], view.size)[0]
            assert (sil[ap] & drawn[ap]).sum() / (sil[ap] | drawn[ap]).sum() > 0.8
    # what the fingers sweep between closed and open, in the silhouettes and in the renders
    moved_sil, moved_drawn = sil[lo] ^ sil[hi], drawn[lo] ^ drawn[hi]
    assert moved_drawn.sum() > 100
    assert (moved_sil & moved_drawn).sum() / (moved_sil | moved_drawn).sum() > 0.4
    # NaN or no opening: the URDF's rest pose (the 2F-85 rests open)
    rest = pl.robot_masks(robot, q, T_wb, T_cam, view, np.nan)[0]
    assert (rest == pl.robot_masks(robot, q, T_wb, T_cam, view)[0]).all()
    assert (rest ^ sil[hi]).sum() < (rest ^ sil[lo]).sum()


def test_grid_masks_and_weighted_mean():
    m = np.zeros((2, 8, 16), bool)
    m[0, :4, :8] = True  # one quarter of the first frame
    g = pl.grid_masks(m, (4, 2))
    assert g.shape == (2, 2, 4) and g[0, 0, :2].all() and g.sum() == 2
    assert pl.grid_masks(g, (4, 2)) is not None and (pl.grid_masks(g, (4, 2)) == g).all()
    assert pl.grid_size((640, 360)) == (pl.GRID_WIDTH, round(360 * pl.GRID_WIDTH / 640))
    view = pl.ImageView(K, (4, 2), weight=np.array([1.0, 0.0, 3.0]))
    assert view.mean(np.array([1.0, 5.0, 2.0]), np.array([0, 1, 2])) == (1.0 + 6.0) / 4.0
    assert pl.ImageView(K, (4, 2)).mean(np.array([1.0, 2.0]), np.array([0, 1])) == 1.5


def _actor_from(robot, shift):
    """A clip (`_clip`), its tool poses, and an actor mask drawn by the robot from a base moved by
    `shift(step, side, up)` (metres) from the plain placement's; with its coverage function."""
    n = 6
    T_wc, T_wh = _clip(n)
    T_wt = robot.tool_from_hand(T_wh)
    plain = pl.place_base(robot, T_wt, None, T_wc, hand="right")
    settings = robot.spec.placement
    up, f = np.array(settings.world_up), np.array(plain.report["forward"])
    side = np.cross(up, f)
    alt = plain.T_world_base.copy()
    alt[:3, 3] -= shift(settings.search_radius_m / pl.GRID_STEPS, side, up)
    assert pl.workspace(robot).margins(np.linalg.inv(alt) @ T_wt).min() >= settings.margin_m  # it reaches
    _, _, res_alt = pl.start_configuration(robot, alt, T_wt, np.ones(n, bool), T_wc, settings, return_trajectory=True,
                                           hand="right")
    view = pl.image_view(K, (640, 480))
    actor = pl.robot_masks(robot, res_alt.joints, alt, T_wc, view)

    def coverage(p):
        cov, ratio = pl.coverage_terms(pl.robot_masks(robot, p.trajectory.joints, p.T_world_base, T_wc, view), actor)
        return float(np.median(cov)), float(np.median(ratio))

    return T_wc, T_wt, actor, coverage, up


def test_screen_moves_the_base_to_where_the_arm_was(robots, monkeypatch):
    """An actor mask drawn by the robot from another reaching base (one grid step aside and one down):
    the base screen finds a base and branch that cover it better than any branch at the human-like
    start base does (the image term without the screen)."""
    robot = robots("ur10_2f85")
    T_wc, T_wt, actor, coverage, _ = _actor_from(robot, lambda step, side, up: step * pl.GRID_STEPS / 2 * (side + up))
    screened = pl.place_base(robot, T_wt, None, T_wc, hand="right", K=K, image_size=(640, 480), actor_mask=actor)
    assert screened.report["screen"]["bases"] > 1 and screened.trajectory.valid.all()
    monkeypatch.setattr(pl, "SCREEN_BASES", 1)  # the start base only
    start_only = pl.place_base(robot, T_wt, None, T_wc, hand="right", K=K, image_size=(640, 480), actor_mask=actor)
    assert "screen" not in start_only.report
    (cov_s, ratio_s), (cov_0, _) = coverage(screened), coverage(start_only)
    assert cov_s > 0.65 and ratio_s < 1.2, (cov_s, ratio_s)
    assert cov_s > cov_0 + 0.1, (cov_s, cov_0)


def test_screen_skips_only_pairs_that_cannot_be_finalists(robots, monkeypatch):
    """The screen draws pairs in order of their cost without the image term and stops where that
    cost passes the FINALISTS-th best full cost: the finalists are those of drawing every pair."""
    robot = robots("ur10_2f85")
    n = 6
    T_wc, T_wh = _clip(n)
    T_wt = robot.tool_from_hand(T_wh)
    view = pl.image_view(K, (640, 480))
    T_ch = np.linalg.inv(T_wc) @ T_wh
    actor = pl.human_arm_masks(T_ch, "right", view)
    drawn = []
    draw = pl.robot_masks

    def counted(robot_, q, *a, **k):
        drawn.append(len(np.atleast_2d(q)))
        return draw(robot_, q, *a, **k)

    monkeypatch.setattr(pl, "robot_masks", counted)
    screens = {}
    for chunk in (1, 10**6):  # one pair at a time, or every pair in one batch (nothing skipped)
        monkeypatch.setattr(pl, "SCREEN_CHUNK", chunk)
        drawn.clear()
        p = pl.place_base(robot, T_wt, None, T_wc, hand="right", K=K, image_size=(640, 480), actor_mask=actor)
        screens[chunk] = (p.report["screen"], sum(drawn), p.T_world_base)
    (s1, d1, T1), (s_all, d_all, T_all) = screens[1], screens[10**6]
    assert s1 == s_all and np.array_equal(T1, T_all)
    assert len(s1["finalists"]) == pl.FINALISTS
    assert d1 < d_all  # some pairs were not drawn


def test_refine_lowers_the_full_cost_off_the_grid(robots, monkeypatch):
    """An actor mask drawn by the robot from a base between grid positions (a step and a third aside
    and a third of a step down from the start): the pattern search after the screen moves the base
    off the grid within its budget, lowers the full cost it reports, keeps the base below the
    camera, and the arm still covers the mask and reaches every frame."""
    robot = robots("ur10_2f85")
    T_wc, T_wt, actor, coverage, up = _actor_from(robot, lambda step, side, up: step * (1.0 + 1.0 / 3.0) * side + step / 3.0 * up)
    refined = pl.place_base(robot, T_wt, None, T_wc, hand="right", K=K, image_size=(640, 480), actor_mask=actor)
    info = refined.report["refine"]
    assert 0 < info["evaluated"] <= pl.REFINE_EVALS and info["moves"] >= 1 and info["moved_m"] > 0
    assert info["cost"] < info["start_cost"]
    assert (refined.T_world_base[:3, 3] - T_wc[0, :3, 3]) @ up <= -0.1 + 1e-9  # below the camera
    assert refined.trajectory.valid.all()
    monkeypatch.setattr(pl, "REFINE_EVALS", 0)
    grid_only = pl.place_base(robot, T_wt, None, T_wc, hand="right", K=K, image_size=(640, 480), actor_mask=actor)
    assert "refine" not in grid_only.report
    assert not np.allclose(grid_only.T_world_base, refined.T_world_base)
    (cov_r, ratio_r), (cov_g, _) = coverage(refined), coverage(grid_only)
    assert cov_r > 0.9 and cov_r > cov_g - 0.02 and ratio_r < 1.3, (cov_r, cov_g, ratio_r)
