"""Choose where the robot base stands for a clip, so the arm reaches like the human arm did.

An egocentric video has no robot, so the base pose is a choice. The human arm enters the image
from below and behind the camera; we put the base there and then move it, deterministically,
until the whole gripper trajectory is inside the arm's workspace with a margin.

Procedure (all in the world frame of the camera poses, `up` = settings.world_up):

1. Forward f = the mean camera viewing direction projected on the ground plane, unit; right r
   = the camera's x axis on the ground plane. Start p0 = mean camera position - behind_m * f
   - below_m * up + side_m * r (- side_m * r for a left hand; 0 when the hand is unknown).
   Base z axis = up.
2. Workspace model from the robot itself: 4000 random joint configurations give positions of
   the wrist point w (the origin of the last arm link, fixed in the tool frame, so orientation
   needs are counted) around the shoulder s (origin of the first moving link at rest);
   r_min, r_max = the 2nd and 99.5th percentiles of |w - s|. The margin of a target is
   min(r_max - |w - s|, |w - s| - r_min), metres.
3. Candidates: p0 + a grid of offsets (GRID_STEPS steps each way, out to search_radius_m, along
   f, sideways and up) times 8 yaws. A candidate must stay behind the camera plane (or in it)
   and below the camera. Its margin is the smallest margin over the valid frames. Candidates
   are ranked by: margin capped at settings.margin_m (reach first), then nearness to p0, then
   yaw nearest facing forward, then the full margin.
4. The winner is verified on up to 40 frames (those its trajectory solves within the IK bounds
   count as solved, the others get batched IK); the report says how many solved. If IK finds
   no solution for its first frame (the workspace model is a shell around the shoulder: joint
   limits can keep an arm from the hand's orientations all the same), the base is chosen among
   the candidates by batched IK on a few frames instead (`_base_by_ik`, report `ik_fallback`).
5. The start configuration: of the IK solutions for the first valid frame (64 random starts),
   the 4 that look most like a human arm from the camera are tracked through the clip, and the
   one whose trajectory looks best wins (`arm_look_cost`: the arm at least camera_clearance_m
   from the camera, below the tool in the image, its forearm running from the wrist towards the
   acting hand's shoulder as a human forearm does, few invalid frames). Pass it on:
   `solve_trajectory(..., q_init=placement.q_start)`; tracking keeps that branch.
6. With the clip's intrinsics K (and best with its actor mask), the look cost also scores the
   image: the robot's silhouette (each visual mesh's convex hull, parts of one link merged where
   that does not swell them, the gripper's fingers at the frame's aperture; projected and filled
   on a GRID_WIDTH-cell image) against the human arm (the mask, or an arm modelled from the hand
   pose towards the shoulder), IMAGE_WEIGHT x (1 - Dice), which falls both when the arm is left
   uncovered and when the robot is much larger than it (links near the camera), plus a gentle
   hinge on the area beyond AREA_LIMIT times the arm's (`image_cost`); frames may be weighted
   (e.g. by the hand detector's confidence).
7. With K, the base is chosen on the image too: every reaching position of step 3 (up to
   SCREEN_BASES, the best yaw of each) is screened by carrying the start's tracked arm branches
   there with a few damped least-squares steps on SCREEN_FRAMES frames and scoring them as in
   step 5; the FINALISTS best (position, branch) pairs are tracked through the clip and the
   lowest full cost, the human-like start base's included, wins (`_screen_bases`).
8. Then off the grid: a pattern search moves the winner by the grid's step and its halves along
   forward, sideways and up while that lowers its full cost (`_refine_base`, REFINE_EVALS
   positions at most).

A user-given `settings.T_world_base` skips the search (its margin is still reported).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from embodiswap.robots.ik import numpy_chain
from embodiswap.robots.robot import Robot, load_meshes, visual_hulls
from embodiswap.robots.spec import PlacementSettings


@dataclass(frozen=True)
class Placement:
    """A base pose and how well it reaches the clip.

    Attributes:
        T_world_base: (4, 4) base pose in the world frame.
        margin_m: smallest workspace margin over the valid frames (negative: some target is outside).
        margins_m: (T,) margin per frame (NaN for invalid frames).
        ik_checked: frames verified by IK.
        ik_solved: of those, frames IK solved within the bounds.
        report: how the pose was chosen (start, offset, yaw, candidates, source).
        q_start: (J,) human-looking IK solution for the first valid frame, or None.
        trajectory: the IK trajectory tracked from `q_start` with the robot's IK settings while
            choosing it (`solve_trajectory(robot, inv(T_world_base) @ T_world_tool, valid,
            q_init=q_start, init_solves=K is not None)` gives the same), so the caller need not
            solve it again; or None.
    """

    T_world_base: np.ndarray
    margin_m: float
    margins_m: np.ndarray
    ik_checked: int
    ik_solved: int
    report: dict = field(default_factory=dict)
    q_start: np.ndarray | None = None
    trajectory: object | None = None


@dataclass(frozen=True)
class Workspace:
    """Reach model of an arm: wrist point in the tool frame, shoulder in the base frame, radii."""

    wrist_in_tool: np.ndarray
    shoulder_in_base: np.ndarray
    r_min: float
    r_max: float

    def wrist(self, T_tool: np.ndarray) -> np.ndarray:
        """(..., 3) the wrist point of tool poses (..., 4, 4), in their frame."""
        return T_tool[..., :3, :3] @ self.wrist_in_tool + T_tool[..., :3, 3]

    def margin_at(self, r: np.ndarray) -> np.ndarray:
        """(...) margin in metres of wrist points at distances `r` (...) from the shoulder."""
        return np.minimum(self.r_max - r, r - self.r_min)

    def margins(self, T_base_tool: np.ndarray) -> np.ndarray:
        """(...) margin in metres of tool poses (..., 4, 4) given in the base frame."""
        return self.margin_at(np.linalg.norm(self.wrist(T_base_tool) - self.shoulder_in_base, axis=-1))


def _fk_link(robot: Robot, q: np.ndarray, link: str) -> np.ndarray:
    import torch

    chain = robot.chain
    with torch.no_grad():
        out = chain.forward_kinematics(torch.from_numpy(q), end_only=False)
    if link in out:
        return out[link].get_matrix().numpy()
    raise KeyError(link) from None


def workspace(robot: Robot, samples: int = 4000, seed: int = 0) -> Workspace:
    """The reach model of `robot` (cached on the robot)."""
    ws = robot.__dict__.get("_workspace")
    if ws is not None:
        return ws
    rng = np.random.default_rng(seed)
    q = robot.sample_joints(samples, rng)
    T_tool = robot.fk(q)
    last_link = robot.arm_joints[-1].child
    first_link = robot.arm_joints[0].child
    T_last = _fk_link(robot, q[:1], last_link)[0]
    wrist_in_tool = (np.linalg.inv(T_tool[0]) @ np.append(T_last[:3, 3], 1.0))[:3]
    shoulder = _fk_link(robot, np.zeros((1, robot.dof)), first_link)[0][:3, 3]
    w = T_tool[:, :3, :3] @ wrist_in_tool + T_tool[:, :3, 3]
    r = np.linalg.norm(w - shoulder, axis=-1)
    ws = Workspace(wrist_in_tool, shoulder, float(np.percentile(r, 2)), float(np.percentile(r, 99.5)))
    robot.__dict__["_workspace"] = ws
    return ws


def _base_pose(origin: np.ndarray, forward: np.ndarray, up: np.ndarray, yaw: float) -> np.ndarray:
    side = np.cross(up, forward)
    x = np.cos(yaw) * forward + np.sin(yaw) * side
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(up, x), up, origin
    return T


SEARCH_CHUNK_ELEMENTS = 2_000_000
"""`_search_margins` measures at most this many (candidate, frame) distances at a time."""


def _search_margins(ws: Workspace, poses: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(...) the smallest margin over tool poses `targets` (N, 4, 4) of base poses `poses` (..., 4, 4),
    all in the world frame; 0 without targets. The margin of a target depends on the base only
    through the shoulder's world position, so it is measured from there (`Workspace.margins`)."""
    out = np.zeros(poses.shape[:-2])
    if not len(targets) or not out.size:
        return out
    wrist = ws.wrist(targets)  # (N, 3) world
    shoulder = (poses[..., :3, :3] @ ws.shoulder_in_base + poses[..., :3, 3]).reshape(-1, 3)
    flat = out.reshape(-1)
    step = max(1, SEARCH_CHUNK_ELEMENTS // len(wrist))
    for a in range(0, len(shoulder), step):
        flat[a:a + step] = ws.margin_at(np.linalg.norm(wrist[None] - shoulder[a:a + step, None], axis=-1)).min(axis=1)
    return out


def place_base(
    robot: Robot,
    T_world_tool: np.ndarray,
    valid: np.ndarray | None,
    T_world_camera: np.ndarray,
    settings: PlacementSettings | None = None,
    verify_ik: bool = True,
    *,
    hand: str | None = None,
    K: np.ndarray | None = None,
    image_size: tuple[int, int] | None = None,
    actor_mask: np.ndarray | None = None,
    aperture_m: np.ndarray | None = None,
    frame_weight: np.ndarray | None = None,
) -> Placement:
    """Choose the base pose for a clip (see the module docstring for the procedure).

    Args:
        robot: the robot.
        T_world_tool: (T, 4, 4) wanted tool poses in the world frame.
        valid: (T,) frames that have a target (default: those with finite poses).
        T_world_camera: (T, 4, 4) camera poses in the world frame (OpenCV convention).
        settings: placement settings (default: the robot's spec).
        verify_ik: check the winner with batched IK on up to 40 frames, and choose `q_start`.
        hand: "right" or "left", the acting hand: the base starts on that side, like its shoulder.
        K: (3, 3) the clip's intrinsics, pixels. With it the start configuration and the base
            are also scored on the image: how the robot's projected silhouette overlaps the human
            arm (`image_cost`, steps 6-7 of the module docstring). Without it, no image term and
            the placement is the one made without these keywords.
        image_size: (width, height) of the clip's frames, pixels (default: 2 cx by 2 cy).
        actor_mask: (T, H, W) bool the arm the robot replaces (e.g. `segment/dominant_mask`),
            scored against with K; without it the arm is modelled from the hand poses
            (`human_arm_masks`), a weaker guide. Any resolution of the same aspect (it is
            resized to the scoring grid; `grid_masks` does that chunk by chunk).
        aperture_m: (T,) gripper opening per frame, metres (NaN: unknown): the silhouette's
            fingers are drawn at it (default: the URDF's rest opening).
        frame_weight: (T,) weight of each frame in the image term (e.g. the hand detector's
            confidence, so a few doubtful detections sway the choice less); default equal.

    Returns:
        Placement with the base pose, margin and report.
    """
    settings = settings or robot.spec.placement
    T_tool = np.asarray(T_world_tool, dtype=np.float64).reshape(-1, 4, 4)
    T_cam = np.asarray(T_world_camera, dtype=np.float64).reshape(-1, 4, 4)
    ok = np.all(np.isfinite(T_tool), axis=(1, 2))
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(-1)
    ws = workspace(robot)
    up = np.asarray(settings.world_up, dtype=np.float64)
    up /= np.linalg.norm(up)
    cam_pos = T_cam[:, :3, 3].mean(axis=0)
    f = T_cam[:, :3, 2].mean(axis=0)
    f = f - np.dot(f, up) * up
    if np.linalg.norm(f) < 1e-6:  # camera looking straight down: use its image "down" direction
        f = T_cam[:, :3, 1].mean(axis=0)
        f = -(f - np.dot(f, up) * up)
    f /= np.linalg.norm(f)
    side = np.cross(up, f)  # left of forward
    right = -side
    sign = {"right": 1.0, "left": -1.0}.get(hand or "", 0.0)
    targets = T_tool[ok]
    report: dict = {"frames": int(len(T_tool)), "valid_frames": int(ok.sum())}

    def margins_for(T_world_base: np.ndarray) -> np.ndarray:
        return ws.margins(np.linalg.inv(T_world_base) @ targets) if len(targets) else np.zeros(0)

    if settings.T_world_base is not None:
        T_best = np.asarray(settings.T_world_base, dtype=np.float64)
        report.update(source="user")
    else:
        p0 = cam_pos - settings.behind_m * f - settings.below_m * up + sign * settings.side_m * right
        yaws = np.arange(8) * (np.pi / 4)
        turns = np.stack([_base_pose(np.zeros(3), f, up, yaw) for yaw in yaws])  # (Y, 4, 4) at the origin
        scored = []
        n_cand = 0

        def search(centre: np.ndarray, extent: float, behind_camera: bool) -> None:
            nonlocal n_cand
            offs = np.arange(-GRID_STEPS, GRID_STEPS + 1) * (extent / GRID_STEPS)
            da, ds, du = (x.reshape(-1, 1) for x in np.meshgrid(offs, offs, offs, indexing="ij"))
            origins = centre + da * f + ds * side + du * up
            # Stay below the camera and (as a human shoulder is) behind it or in its plane; the
            # tolerance keeps the grid's positions in that plane whatever the rounding
            origins = origins[shoulder_places(origins - cam_pos, f, up, behind_camera)]
            poses = np.broadcast_to(turns, (len(origins),) + turns.shape).copy()  # (O, Y, 4, 4)
            poses[:, :, :3, 3] = origins[:, None]
            margin = _search_margins(ws, poses, targets)
            for i, origin in enumerate(origins):
                dist = float(np.linalg.norm(origin - p0))
                for j, yaw in enumerate(yaws):
                    n_cand += 1
                    m = float(margin[i, j])
                    # Meeting the wanted margin matters first, then nearness to the start.
                    key = (round(min(m, settings.margin_m), 4), -round(dist, 6), -min(yaw, 2 * np.pi - yaw), m)
                    scored.append((key, n_cand, (poses[i, j], origin, yaw, dist)))

        search(p0, settings.search_radius_m, True)
        scored.sort(key=lambda x: (x[0], -x[1]), reverse=True)
        near_hand = bool(len(targets)) and scored[0][0][3] < 0.0
        if near_hand:
            # an arm too short to reach the hand from a shoulder's place (the SO-100/SO-101 reach
            # about 0.4 m): stand it near the hand instead, as on a table in front of the camera
            reach = ws.r_max
            search(targets[:, :3, 3].mean(axis=0) - 0.5 * reach * up - 0.5 * reach * f, 2 * reach / 3, False)
            scored.sort(key=lambda x: (x[0], -x[1]), reverse=True)
        # the best few positions that reach as well as the best one (each with its best yaw): the
        # start configuration's look cost chooses among them below
        shortlist, seen = [], set()
        for key, _, cand in scored:
            if key[0] < scored[0][0][0] or len(shortlist) >= SCREEN_BASES:
                break
            if tuple(cand[1].round(6)) not in seen:
                seen.add(tuple(cand[1].round(6)))
                shortlist.append(cand)
        T_best, origin, yaw, dist = shortlist[0]
        report.update(source="search near the hand" if near_hand else "search", start=p0.round(4).tolist(),
                      forward=f.round(4).tolist(), offset_m=round(dist, 4), yaw_deg=round(float(np.rad2deg(yaw)), 1),
                      candidates=n_cand)
    margins = np.full(len(T_tool), np.nan)
    if len(targets):
        margins[ok] = margins_for(T_best)
    margin = float(np.nanmin(margins)) if ok.any() else float("nan")
    checked = solved = 0
    q_start = trajectory = None
    if verify_ik and len(targets):
        from embodiswap.robots.ik import solve_poses, solve_trajectory

        bound = np.array([robot.spec.ik.max_position_error_m, robot.spec.ik.max_orientation_error_rad])

        def adopt(candidate: tuple) -> None:
            """Take another base (T_world_base, origin, yaw, offset): its report entries and margins."""
            nonlocal T_best, origin, yaw, dist, margin
            T_best, origin, yaw, dist = candidate
            report.update(offset_m=round(dist, 4), yaw_deg=round(float(np.rad2deg(yaw)), 1))
            margins[ok] = margins_for(T_best)
            margin = float(np.nanmin(margins))

        # the image term needs the clip's camera: without K the arm's place in the image is a guess
        view = (image_view(K, image_size, actor_mask, aperture_m=aperture_m, weight=frame_weight)
                if K is not None else None)
        ranked = _rank_starts(robot, T_best, T_tool, ok, T_cam, settings, START_CANDIDATES, hand, view)
        if ranked is None and report.get("source", "").startswith("search"):
            # the reach model said yes and IK says no (an arm whose joint limits, not its length,
            # keep it from the hand's poses): choose the base by IK on a few frames instead
            fallback, fb_info = _base_by_ik(robot, scored, targets, bound)
            report.update(ik_fallback=fb_info)
            if fallback is not None:
                adopt(fallback)
                shortlist = [fallback]
                ranked = _rank_starts(robot, T_best, T_tool, ok, T_cam, settings, START_CANDIDATES, hand, view)
        if ranked is not None and view is not None and report.get("source", "").startswith("search") and len(shortlist) > 1:
            # the base too is chosen by how the arm covers the human arm: every reaching position is
            # screened with the start's arm branches (cheaply), the best few are tracked in full
            better, screen_info = _screen_bases(robot, shortlist, ranked, T_tool, ok, T_cam, settings, hand, view)
            report.update(screen=screen_info)
            if better is not None:
                adopt(better[0])
                ranked = better[1]
        if ranked is not None and view is not None and report.get("source", "").startswith("search") and REFINE_EVALS:
            # then moved off the grid: a pattern search on the full cost around the chosen base
            moved, refine_info = _refine_base(robot, (T_best, origin, yaw, dist), ranked, p0, (f, side, up), cam_pos,
                                              not near_hand, settings.search_radius_m / GRID_STEPS, T_tool, ok,
                                              T_cam, settings, hand, view)
            report.update(refine=refine_info)
            if moved is not None:
                adopt(moved[0])  # (the same yaw)
                ranked = moved[1]
        if ranked is None:
            report.update(start_configuration={"solutions": 0})
        else:
            q_start = ranked.q
            trajectory = solve_trajectory(robot, np.linalg.inv(T_best) @ T_tool, ok, q_init=q_start,
                                          init_solves=view is not None,
                                          resume=ranked.result if view is not None else None)
            report.update(start_configuration=ranked.info)
        pick = spread(len(targets), 40)
        # a frame the trajectory solved within the bounds is solved; only the others get the batch
        todo = pick if trajectory is None else pick[~np.all(trajectory.error[ok][pick] <= bound, axis=1)]
        _, err = solve_poses(robot, np.linalg.inv(T_best) @ targets[todo])
        checked, solved = len(pick), len(pick) - len(todo) + int(np.all(err <= bound, axis=1).sum())
    report.update(margin_m=round(margin, 4), wanted_margin_m=settings.margin_m, ik_checked=checked, ik_solved=solved,
                  workspace={"r_min_m": round(ws.r_min, 4), "r_max_m": round(ws.r_max, 4)})
    return Placement(T_world_base=T_best, margin_m=margin, margins_m=margins, ik_checked=checked, ik_solved=solved,
                     report=report, q_start=q_start, trajectory=trajectory)


def shoulder_places(rel: np.ndarray, forward: np.ndarray, up: np.ndarray, behind_camera: bool) -> np.ndarray:
    """(N,) bool: which base positions, `rel` (N, 3) from the camera, are where the search puts a
    base: at least 10 cm below the camera and (with `behind_camera`, as a human shoulder is)
    behind it or in its plane; the tolerance keeps the grid's positions in that plane whatever the
    rounding."""
    return ~((behind_camera & (rel @ forward > 1e-9)) | (rel @ up > -0.1 + 1e-9))


def spread(n: int, k: int) -> np.ndarray:
    """Indices of k (at most n) items spread evenly over n, first and last included."""
    return np.unique(np.linspace(0, n - 1, min(k, n)).round().astype(int))


REFINE_EVALS = 20
"""Base positions the pattern search after the screen (`_refine_base`) scores at most (0: no search)."""
REFINE_LEVELS = 3
"""Step sizes of that search: the grid's step, then halved while no move helps, this many in all."""


def _refine_base(robot: Robot, start: tuple, ranked: _Ranked, p0: np.ndarray, axes: tuple, cam_pos: np.ndarray,
                 behind_camera: bool, step_m: float, T_world_tool: np.ndarray, valid: np.ndarray,
                 T_world_camera: np.ndarray, settings: PlacementSettings, hand: str | None, view: ImageView):
    """Move the chosen base off the search grid where that lowers its full cost.

    A pattern search: from `start` = (T_world_base, origin, yaw, offset), moves of +-h along the
    forward, sideways and up axes (`axes`), h = `step_m` (the grid's step) first, halved when no
    move helps (REFINE_LEVELS sizes); a move that lowers the cost is taken and the same direction
    tried first next. A moved base is scored as the screen's finalists are: the current arm branch
    carried there by damped least-squares steps on the first valid frame, tracked through the clip
    and costed by `_trajectory_cost`, plus BASE_OFFSET_WEIGHT per metre from the start position
    `p0`. Positions stay below the camera and (with `behind_camera`) behind its plane, like the
    grid's. At most REFINE_EVALS positions are scored.

    The grid's cells are a reach-model step apart, while the arm's cover of the human arm changes
    within one (on the saved inputs of the three shared clips, cover / area kitchen 0.500 / 1.83 ->
    0.551 / 1.56, spray 0.584 / 1.21 -> 0.599 / 1.23, GIF 0.682 / 1.34 -> 0.713 / 1.33, rendered).

    Returns:
        ((T_world_base, origin, yaw, offset), _Ranked) of a better base, or None; and a report.
    """
    from embodiswap.robots.ik import refine

    first = int(np.flatnonzero(valid)[0])
    start_cost = ranked.total + BASE_OFFSET_WEIGHT * start[3]
    best, best_cost, best_rank = start, start_cost, ranked
    dirs = [a * s for a in axes for s in (1.0, -1.0)]
    h, level, evals, moves = step_m, 1, 0, 0
    while level <= REFINE_LEVELS and evals < REFINE_EVALS:
        # the moves of this step size in the order they are tried, scored together (tracked in one
        # batch); the first that lowers the cost is taken, as if they were scored one by one
        tried = []
        for k in range(len(dirs)):
            origin = best[1] + h * dirs[k]
            if len(tried) < REFINE_EVALS - evals and shoulder_places((origin - cam_pos)[None], axes[0], axes[2],
                                                                     behind_camera)[0]:
                tried.append((k, origin))  # (else in front of the camera or not below it: not where a shoulder is)
        if not tried:  # no move of this size keeps the shoulder below and behind the camera
            h, level = h / 2, level + 1
            continue
        T_wbs = np.repeat(best[0][None], len(tried), axis=0)
        T_wbs[:, :3, 3] = [o for _, o in tried]
        q0 = refine(robot, np.repeat(best_rank.q[None], len(tried), axis=0),
                    np.linalg.inv(T_wbs) @ T_world_tool[first], SCREEN_ITERATIONS, robot.spec.ik)
        ranked_moves = _rank_bases(robot, T_wbs, q0, T_world_tool, valid, T_world_camera, settings, hand, view,
                                   best_rank.scoring)
        improved = False
        for i, ((k, origin), r) in enumerate(zip(tried, ranked_moves)):
            dist = float(np.linalg.norm(origin - p0))
            cost = r.total + BASE_OFFSET_WEIGHT * dist
            if cost < best_cost - 1e-6:
                best, best_cost, best_rank, improved = (T_wbs[i], origin, best[2], dist), cost, r, True
                moves += 1
                dirs.insert(0, dirs.pop(k))  # the direction that helped is tried first next
                break
        evals += i + 1
        if not improved:
            h, level = h / 2, level + 1
    info = {"evaluated": evals, "moves": moves, "start_cost": round(start_cost, 4), "cost": round(best_cost, 4),
            "moved_m": round(float(np.linalg.norm(best[1] - start[1])), 4)}
    return (None if best is start else (best, best_rank)), info


FALLBACK_FRAMES = 6
"""`_base_by_ik`: frames (spread over the clip) each base candidate is solved on."""
FALLBACK_BASES = 24
"""`_base_by_ik`: base candidates tried at most (distinct positions first, in the search's order)."""


def _base_by_ik(robot: Robot, scored: list, targets: np.ndarray, bound: np.ndarray) -> tuple[tuple | None, dict]:
    """The base candidate (as `place_base`'s search ranks them) on which batched IK solves the most of
    FALLBACK_FRAMES frames, trying at most FALLBACK_BASES of them (each position's best yaw first,
    then its other yaws) and stopping at one that solves all; (None, info) if none solves any."""
    from embodiswap.robots.ik import solve_poses

    pick = spread(len(targets), FALLBACK_FRAMES)
    first, rest, seen = [], [], set()
    for _, _, cand in scored:
        key = tuple(cand[1].round(6))
        (rest if key in seen else first).append(cand)
        seen.add(key)
    best, best_n, tried = None, 0, 0
    for cand in (first + rest)[:FALLBACK_BASES]:
        tried += 1
        _, err = solve_poses(robot, np.linalg.inv(cand[0]) @ targets[pick])
        n = int(np.all(err <= bound, axis=1).sum())
        if n > best_n:
            best, best_n = cand, n
            if n == len(pick):
                break
    return best, {"tried": tried, "frames": int(len(pick)), "solved": best_n}


START_CANDIDATES = 4
"""First-frame IK solutions (the best-looking ones) tracked through the clip and compared."""
GRID_STEPS = 4
"""The base search's grid has 2 GRID_STEPS + 1 positions along each axis (forward, sideways, up), out
to the search extent each way: 9 x 9 x 9 at steps of search_radius_m / 4. 4 rather than 2 (5 x 5 x 5 at
half the radius): on the saved arrays of the kitchen, spray-bottle and GIF clips, with SCREEN_BASES
200 and the area hinge, the grid coverage / area went 0.668 / 1.761 -> 0.677 / 1.554 (kitchen),
0.844 / 1.744 -> 0.748 / 1.502 (spray), 0.741 / 1.323 -> 0.741 / 1.323 (GIF): the arm's better
places lay between the coarse grid's."""
SCREEN_BASES = 200
"""With the image term, at most this many reaching base positions (the best yaw of each, nearest the
human-like start first) are screened: the start's tracked arm branches are moved to each by a few
damped least-squares steps on SCREEN_FRAMES frames and their look and coverage scored there. On the
three clips' saved arrays 200 chose the bases 400 did (128 did not on the GIF): placement took 5-10 s
(with 6 screen frames) against 13-17 s (400 bases on 10 frames)."""
SCREEN_FRAMES = 6
"""Frames (of the image term's) a screened base position is scored on: 6 chose the bases 10 did on the
three clips (5 did not), a third faster; the finalists are scored on IMAGE_FRAMES."""
SCREEN_ITERATIONS = 40
"""Damped least-squares steps that carry an arm branch from the reference base to a screened one."""
FINALISTS = 4
"""Screened (base position, arm branch) pairs with the lowest screen costs that are then tracked
through the whole clip and scored like the reference base's start; the lowest full cost wins."""
BASE_OFFSET_WEIGHT = 0.2
"""Look cost per metre a base candidate stands from the human-like start (ties go to the nearest)."""
SCREEN_CHUNK = 8
"""Screened pairs whose silhouettes are drawn in one batch (between checks of whether any pair left can
still be a finalist)."""

SHOULDER_IN_CAMERA_M = np.array([0.2, 0.35, -0.1])
"""Where a right shoulder is in an egocentric camera's frame (x right, y down, z forward), metres;
a left shoulder has x negated. The human forearm runs from the wrist towards it."""
FOREARM_WEIGHT = 1.0
"""Weight of the forearm-direction term of `arm_look_cost` (1 - cos of the angle: 0 to 2)."""


IMAGE_WEIGHT = 6.0
"""Weight of the image term of `arm_look_cost`: 1 - the Dice overlap of the robot's silhouette and
the human arm, 0 (the robot is exactly where the arm was) to 1 (no overlap). Dice = 2 |R & A| /
(|R| + |A|) = 2 c / (1 + a) for coverage c and area ratio a: it falls both when the robot leaves
the arm uncovered and when it is much larger than the arm (a link near the camera). 6 rather than
3: on the kitchen clip's saved arrays, with 3 the arm's look terms outweighed a base whose arm
covered the arm better (grid coverage 0.54 against 0.69)."""
AREA_LIMIT = 1.5
"""Robot-over-arm area ratio above which `image_cost` adds the area hinge (the issue's goal for real
clips: at most 1.5 times the arm's area)."""
AREA_WEIGHT = 0.15
"""Slope of the area hinge, in units of IMAGE_WEIGHT per unit of area ratio beyond AREA_LIMIT. Dice
alone trades area for coverage evenly, so a robot 1.7 times the arm's size that covers a little more
of it wins; the hinge tips that. On the saved arrays (dense grid) weights 0.1 and 0.2 chose the same
bases on all three clips; 0.05 left the spray clip at 1.74. A steeper term (0.5 and more, tried on the
coarse grid) gave up coverage: the spray clip's rendered coverage fell from 0.80 to 0.58."""
AREA_EXCESS_CAP = 3.0
"""The hinge counts at most this much area ratio beyond AREA_LIMIT (a link right at the camera would
otherwise outweigh everything), so the image term stays within `IMAGE_TERM_MAX`."""
IMAGE_TERM_MAX = IMAGE_WEIGHT * (1.0 + AREA_WEIGHT * AREA_EXCESS_CAP)
"""The image term's largest value (no overlap, the largest hinge): the base screen's pruning bound."""
IMAGE_FRAMES = 10
"""Frames of a candidate trajectory whose silhouettes are scored (spread over the clip)."""
GRID_WIDTH = 160
"""Width in cells of the low-resolution image the coverage is measured on."""
HAND_RADIUS_M = 0.07
"""Radius of the modelled human hand around the palm centre (no actor mask given)."""
FOREARM_RADIUS_M = 0.045
"""Radius of the modelled human forearm, from the palm centre towards the shoulder."""
NEAR_M = 0.03
"""Near plane of the silhouettes, metres in front of the camera (parts are clipped there)."""
OFF_GRID_CELLS = 2
"""`robot_masks` skips a part whose projected vertices all lie more than this many cells beyond one
edge of the grid (it could fill none; the margin covers the polygon fill's rounding)."""
DEFAULT_HFOV_DEG = 90.0
"""Horizontal field of view assumed when the caller gives no intrinsics (4:3 image)."""


@dataclass(frozen=True)
class Silhouette:
    """The robot's visual geometry as convex parts (one per visual), each fixed to a link of the IK chain.

    Links off the chain (e.g. gripper fingers) go to their nearest chain ancestor, at rest.

    Attributes:
        anchors: chain link of each part (a link of `robot.chain`'s forward kinematics).
        points: each part's convex-hull vertices (n_i, 3) in its anchor link's frame, metres
            (links off the chain, e.g. gripper fingers, at the rest configuration).
    """

    anchors: tuple[str, ...]
    points: tuple[np.ndarray, ...]


APERTURE_STEP_M = 0.01
"""The silhouette's gripper is posed at the frame's opening rounded to this step (one model each, cached)."""


MERGE_SWELL = 1.25
"""Visual parts of one link are drawn as one convex hull where that hull's volume is at most this
times the parts' own (a tube and its end caps), which halves the hulls drawn; parts whose joint
hull would swell more (an L-shaped link, the two fingers) stay apart."""


def _merge_parts(parts: list[np.ndarray]) -> list[np.ndarray]:
    """Greedily merge convex point sets (n_i, 3) of one rigid link while `MERGE_SWELL` allows."""
    from scipy.spatial import ConvexHull, QhullError

    def volume(v):
        try:
            return ConvexHull(v).volume if len(v) >= 4 else 0.0
        except QhullError:
            return 0.0

    parts = list(parts)
    vols = [volume(v) for v in parts]
    while len(parts) > 1:
        best = None
        for i in range(len(parts)):
            for j in range(i + 1, len(parts)):
                if vols[i] <= 0 or vols[j] <= 0:
                    continue
                u = volume(np.concatenate([parts[i], parts[j]]))
                swell = u / (vols[i] + vols[j])
                if swell <= MERGE_SWELL and (best is None or swell < best[0]):
                    best = (swell, i, j, u)
        if best is None:
            break
        _, i, j, u = best
        parts[i], vols[i] = np.concatenate([parts[i], parts[j]]), u
        del parts[j], vols[j]
    return parts


def _silhouette_parts(robot: Robot, max_points: int = 48):
    """(urdf, [(link, anchor link, hull vertices (n, 3) in the link's frame)]) of the robot's visual
    meshes (cached on the robot), or None without readable meshes. A link's parts are merged
    where `MERGE_SWELL` allows."""
    if "_silhouette_parts" in robot.__dict__:
        return robot.__dict__["_silhouette_parts"]
    out = None
    try:
        import torch
        from scipy.spatial import ConvexHull, QhullError

        urdf, scene = load_meshes(robot.urdf.path)
        with torch.no_grad():
            chain_links = set(robot.chain.forward_kinematics(torch.zeros(1, robot.dof, dtype=torch.float64), end_only=False))
        parents = scene.graph.transforms.parents
        by_link = visual_hulls(scene)
        parts = []
        for link, vs in by_link.items():
            anchor = link
            while anchor is not None and anchor not in chain_links:
                anchor = parents.get(anchor)
            anchor = anchor or robot.base_link  # above the chain (a pedestal): fixed to the base
            for v in _merge_parts(vs):  # each (merged) visual's own convex hull
                try:
                    v = v[ConvexHull(v).vertices] if len(v) >= 4 else v
                except QhullError:  # a flat part: its points are its outline already
                    pass
                if len(v) > max_points:
                    v = v[np.linspace(0, len(v) - 1, max_points).round().astype(int)]
                parts.append((link, anchor, v))
        if parts:
            out = (urdf, parts)
    except (ImportError, OSError, ValueError, KeyError, AttributeError):  # no or unreadable meshes: no image term
        out = None
    robot.__dict__["_silhouette_parts"] = out
    return out


def silhouette_model(robot: Robot, max_points: int = 48, aperture_m: float | None = None) -> Silhouette | None:
    """The convex parts of `robot`'s visual meshes (cached on the robot); None without meshes.

    With `aperture_m` (metres) the gripper's fingers are posed at that opening (rounded to
    APERTURE_STEP_M), as the renderer draws them; without it (or NaN) at the URDF's rest pose.
    """
    key = None if aperture_m is None or not np.isfinite(aperture_m) else int(round(float(aperture_m) / APERTURE_STEP_M))
    cache = robot.__dict__.setdefault("_silhouettes", {})
    if key in cache:
        return cache[key]
    loaded = _silhouette_parts(robot, max_points)
    model = None
    if loaded is not None:
        urdf, parts = loaded
        actuated = set(urdf.actuated_joint_names)
        values = robot.gripper_joint_values(key * APERTURE_STEP_M) if key is not None and robot.gripper_joints else {}
        try:
            # the gripper's joints at this opening (at rest: zero); the parts' poses relative to their
            # chain link depend on no other joint
            urdf.update_cfg({n: (values.get(n, 0.0) if key is not None else 0.0) for n in robot.gripper_joints if n in actuated})
            graph = urdf.scene.graph
            anchors, points = [], []
            for link, anchor, v in parts:
                T_anchor_link = np.linalg.inv(graph.get(anchor)[0]) @ graph.get(link)[0]
                anchors.append(anchor)
                points.append(v @ T_anchor_link[:3, :3].T + T_anchor_link[:3, 3])
            model = Silhouette(tuple(anchors), tuple(points))
        except (ValueError, KeyError, AttributeError):
            model = None
    cache[key] = model
    return model


@dataclass(frozen=True)
class ImageView:
    """The low-resolution image the robot's coverage of the human arm is scored on.

    Attributes:
        K: (3, 3) intrinsics scaled to the grid.
        size: (width, height) of the grid, cells.
        actor: (T, h, w) bool actor mask of the clip on the grid (the arm the robot replaces), or
            None: then the arm is modelled from the hand pose and the acting side's shoulder.
        aperture_m: (T,) gripper opening per frame, metres (NaN: unknown), or None: the fingers
            of the silhouettes are drawn at it (else at the URDF's rest opening).
        weight: (T,) weight of each frame in the image term (e.g. the hand detector's
            confidence), or None: equal weights.
    """

    K: np.ndarray
    size: tuple[int, int]
    actor: np.ndarray | None = None
    aperture_m: np.ndarray | None = None
    weight: np.ndarray | None = None

    def apertures(self, frames: np.ndarray) -> np.ndarray | None:
        """(n,) the gripper openings of clip frames `frames` (n,), or None."""
        return None if self.aperture_m is None else np.asarray(self.aperture_m, dtype=np.float64)[frames]

    def mean(self, cost: np.ndarray, frames: np.ndarray) -> float:
        """The weighted mean over clip frames `frames` (n,) of a per-frame cost (n,)."""
        w = None if self.weight is None else np.clip(np.nan_to_num(np.asarray(self.weight, np.float64)[frames]), 0, None)
        if w is None or w.sum() <= 0:
            return float(np.mean(cost))
        return float(np.sum(w * cost) / w.sum())


def grid_size(image_size: tuple[int, int], width: int | None = None) -> tuple[int, int]:
    """(w, h) cells of the scoring grid for an image of (width, height) pixels."""
    W, H = int(image_size[0]), int(image_size[1])
    w = width or GRID_WIDTH
    return w, max(1, int(round(H * w / W)))


def grid_masks(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(n, h, w) bool masks (n, H, W) resized to a grid of `size` (w, h): a cell is set when at
    least half of it is (area resampling). For reading a clip's mask chunk by chunk."""
    import cv2

    m = np.asarray(mask)
    w, h = size
    if m.shape[1:] == (h, w):
        return m.astype(bool)
    return np.stack([cv2.resize(f.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) >= 0.5 for f in m]).reshape(len(m), h, w)


def image_view(K: np.ndarray | None = None, image_size: tuple[int, int] | None = None,
               actor_mask: np.ndarray | None = None, width: int | None = None, *,
               aperture_m: np.ndarray | None = None, weight: np.ndarray | None = None) -> ImageView:
    """An `ImageView` from the clip's intrinsics (3, 3), (width, height) pixels and (T, H, W) mask
    (any resolution of the image's aspect: it is resized to the grid), with the per-frame gripper
    opening (T,) and weights (T,) of `ImageView`.

    Without `K` a pinhole camera of DEFAULT_HFOV_DEG over a 4:3 image is assumed; without
    `image_size` the image is 2 cx by 2 cy.
    """
    if K is None:
        f = 320.0 / np.tan(np.deg2rad(DEFAULT_HFOV_DEG) / 2)
        K, image_size = np.array([[f, 0, 320.0], [0, f, 240.0], [0, 0, 1]]), image_size or (640, 480)
    K = np.asarray(K, dtype=np.float64)
    if image_size is None:
        image_size = (int(round(2 * K[0, 2])), int(round(2 * K[1, 2])))
    W, H = int(image_size[0]), int(image_size[1])
    w, h = grid_size((W, H), width)
    Kg = np.diag([w / W, h / H, 1.0]) @ K
    actor = None if actor_mask is None else grid_masks(actor_mask, (w, h))
    return ImageView(Kg, (w, h), actor,
                     None if aperture_m is None else np.asarray(aperture_m, dtype=np.float64).reshape(-1),
                     None if weight is None else np.asarray(weight, dtype=np.float64).reshape(-1))


def _project(K: np.ndarray, p: np.ndarray) -> np.ndarray:
    return (p[..., :2] / p[..., 2:3]) * K[[0, 1], [0, 1]] + K[:2, 2]


def robot_masks(robot: Robot, q: np.ndarray, T_world_base: np.ndarray, T_world_camera: np.ndarray,
                view: ImageView, aperture_m: np.ndarray | float | None = None) -> np.ndarray | None:
    """(N, h, w) bool robot silhouettes on the view's grid for joints q (N, J) and cameras (N, 4, 4) or (4, 4).

    Each convex part is filled as the convex hull of its projected vertices, clipped at NEAR_M in
    front of the camera (a link passing the camera fills much of the image). The gripper is drawn
    at `aperture_m` ((N,) or one value, metres; None or NaN: the URDF's rest opening). None without meshes.
    """
    if silhouette_model(robot) is None:
        return None
    q = np.atleast_2d(q)
    if not len(q):  # no frame to draw (a trajectory with no valid frame among those asked for)
        return np.zeros((0, view.size[1], view.size[0]), bool)
    ap = np.broadcast_to(np.asarray(np.nan if aperture_m is None else aperture_m, dtype=np.float64), (len(q),))
    keys = np.where(np.isfinite(ap), np.round(np.nan_to_num(ap) / APERTURE_STEP_M), -1).astype(int)
    chain = numpy_chain(robot)
    frames = chain.link_poses(q, chain.link_names)
    T_camera_world = np.linalg.inv(np.asarray(T_world_camera, dtype=np.float64))
    T_camera_base = np.broadcast_to(T_camera_world @ T_world_base, (len(q), 4, 4))
    w, h = view.size
    out = np.zeros((len(q), h, w), np.uint8)
    models = {}
    for key in np.unique(keys).tolist():
        models[key] = silhouette_model(robot, aperture_m=None if key < 0 else key * APERTURE_STEP_M)
        if models[key] is None:
            return None
    first = next(iter(models.values()))
    mats: dict[str, np.ndarray] = {}
    for j, anchor in enumerate(first.anchors):
        if anchor not in mats:
            mats[anchor] = T_camera_base @ frames[anchor]
        # a part the gripper's opening does not move (the arm's links) is drawn for every frame at once
        same = all(m.points[j] is first.points[j] or np.array_equal(m.points[j], first.points[j]) for m in models.values())
        groups = [(first.points[j], np.arange(len(q)))] if same else [
            (m.points[j], np.flatnonzero(keys == key)) for key, m in models.items()]
        for v, rows in groups:
            _fill_part(out, rows, v, mats[anchor][rows], view, w, h)
    return out.astype(bool)


def _fill_part(out: np.ndarray, rows: np.ndarray, v: np.ndarray, T: np.ndarray, view: ImageView, w: int, h: int) -> None:
    """Fill one convex part (vertices v (m, 3) in its anchor link) into masks out[rows] (uint8), the
    anchor at camera-frame poses T (n, 4, 4): the hull of its projected vertices, clipped at NEAR_M."""
    import cv2

    p = v @ T[:, :3, :3].transpose(0, 2, 1) + T[:, None, :3, 3]  # (n, m, 3) camera frame
    near = p[..., 2] < NEAR_M
    with np.errstate(divide="ignore", invalid="ignore"):  # rows with near points are redone below
        uv_all = np.round(np.clip(_project(view.K, p), -1e5, 1e5) * 4).astype(np.int32)  # 1/4 cells (shift=2)
    some, every = near.any(axis=1), near.all(axis=1)
    # a part with every vertex more than OFF_GRID_CELLS outside one side of the grid fills no cell
    lo, hi = uv_all.min(axis=1), uv_all.max(axis=1)  # (n, 2)
    m = 4 * OFF_GRID_CELLS
    off = (hi[:, 0] < -m) | (hi[:, 1] < -m) | (lo[:, 0] > 4 * w + m) | (lo[:, 1] > 4 * h + m)
    skip = (every | (off & ~some)).tolist()
    some = some.tolist()
    for i, k in enumerate(rows.tolist()):
        if skip[i]:
            continue  # behind the camera, or off the grid
        if not some[i]:
            uv = uv_all[i]
        else:  # clip the convex part at the near plane: its front vertices and
            pk = p[i]  # where front-back segments cross it
            front, back = pk[~near[i]], pk[near[i]]
            t = (NEAR_M - front[:, None, 2]) / (back[None, :, 2] - front[:, None, 2])
            cut = front[:, None] + t[..., None] * (back[None] - front[:, None])
            pk = np.concatenate([front, cut.reshape(-1, 3)])
            uv = np.round(np.clip(_project(view.K, pk), -1e5, 1e5) * 4).astype(np.int32)
        cv2.fillConvexPoly(out[k], cv2.convexHull(uv), 1, lineType=cv2.LINE_8, shift=2)


def human_arm_masks(T_camera_hand: np.ndarray, hand: str | None, view: ImageView) -> np.ndarray:
    """(N, h, w) bool modelled human arm for hand poses (N, 4, 4) in the camera frame.

    The hand is a disk of HAND_RADIUS_M around the palm centre and the forearm a band of
    FOREARM_RADIUS_M from it towards the acting side's shoulder (`SHOULDER_IN_CAMERA_M`), drawn
    until it nears the camera plane; both with the radius projected at their depth.
    """
    import cv2

    w, h = view.size
    f = float(view.K[0, 0])
    shoulder = SHOULDER_IN_CAMERA_M * np.array([-1.0 if hand == "left" else 1.0, 1.0, 1.0])
    out = np.zeros((len(T_camera_hand), h, w), np.uint8)
    for k, T in enumerate(np.asarray(T_camera_hand)):
        c = T[:3, 3]
        if not np.all(np.isfinite(c)) or c[2] < NEAR_M:
            continue
        u = _project(view.K, c)
        cv2.circle(out[k], (int(round(u[0])), int(round(u[1]))), max(1, int(round(f * HAND_RADIUS_M / c[2]))), 1, -1)
        stop = 1.0 if shoulder[2] > NEAR_M + 0.02 else (c[2] - NEAR_M - 0.02) / (c[2] - shoulder[2])
        for a, b in zip(np.linspace(0, stop, 12)[:-1], np.linspace(0, stop, 12)[1:]):
            pa, pb = c + a * (shoulder - c), c + b * (shoulder - c)
            ua, ub = np.clip(_project(view.K, pa), -1e4, 1e4), np.clip(_project(view.K, pb), -1e4, 1e4)
            thick = int(np.clip(round(2 * f * FOREARM_RADIUS_M / ((pa[2] + pb[2]) / 2)), 1, 4 * w))
            cv2.line(out[k], tuple(int(x) for x in ua.round()), tuple(int(x) for x in ub.round()), 1, thick)
    return out.astype(bool)


def coverage_terms(robot_mask: np.ndarray, actor_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coverage |robot & actor| / |actor| and area ratio |robot| / |actor| of (N, h, w) masks, each (N,).

    Frames with an empty actor get coverage 1 and ratio 0 (nothing to cover)."""
    act = actor_mask.reshape(len(actor_mask), -1).sum(axis=1).astype(np.float64)
    inter = np.logical_and(robot_mask, actor_mask).reshape(len(actor_mask), -1).sum(axis=1)
    area = robot_mask.reshape(len(robot_mask), -1).sum(axis=1)
    ok = act > 0
    cov = np.where(ok, inter / np.maximum(act, 1), 1.0)
    ratio = np.where(ok, area / np.maximum(act, 1), 0.0)
    return cov, ratio


def image_cost(coverage: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """The image term of the look cost: IMAGE_WEIGHT x (1 - Dice), Dice = 2 coverage / (1 + ratio), plus
    IMAGE_WEIGHT x AREA_WEIGHT x the area ratio beyond AREA_LIMIT (at most AREA_EXCESS_CAP of it)."""
    excess = np.clip(np.asarray(ratio, dtype=np.float64) - AREA_LIMIT, 0.0, AREA_EXCESS_CAP)
    return IMAGE_WEIGHT * (1.0 - 2.0 * coverage / (1.0 + ratio) + AREA_WEIGHT * excess)


def arm_look_cost(robot: Robot, q: np.ndarray, T_world_base: np.ndarray, T_world_camera: np.ndarray,
                  clearance_m: float, hand: str | None = None, *, view: ImageView | None = None,
                  actor: np.ndarray | None = None, aperture_m: np.ndarray | float | None = None,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """How unlike a human arm configurations (K, J) look from cameras (K, 4, 4) or one (4, 4), with
    the base at T_world_base (4, 4) or one per configuration (K, 4, 4).

    The arm is the polyline through its joint origins, sampled 8 times per segment. Cost =
    10 x the sum of clearance shortfalls (points nearer the camera than `clearance_m`) + the mean
    height of the points above the tool in the image (camera y points down), metres; with `hand`
    ("right"/"left"), + FOREARM_WEIGHT x (1 - cos) of the angle between the robot's forearm
    (wrist point -> elbow, the links around the middle joint of the arm) and the human forearm
    (wrist -> that side's shoulder, `SHOULDER_IN_CAMERA_M`), so the robot's forearm enters the
    image where the human one does. With `view` and `actor` ((K, h, w) or (h, w) bool masks of the
    human arm on the view's grid), + `image_cost` of the robot's projected silhouette: the share of
    the arm it leaves uncovered and its area beyond the arm's (links near the camera are large),
    the gripper drawn at `aperture_m` ((K,) or one opening, metres; see `robot_masks`).

    Returns:
        cost (K,) and the smallest distance of the arm to the camera (K,), metres.
    """
    names = [robot.base_link] + [j.child for j in robot.arm_joints] + [robot.tool_link]
    frames = numpy_chain(robot).link_poses(q, names)
    pts = np.stack([frames[n][:, :3, 3] for n in names], axis=1)  # (K, L, 3) base frame
    w = np.linspace(0.0, 1.0, 8, endpoint=False)[None, None, :, None]
    dense = (pts[:, :-1, None] * (1 - w) + pts[:, 1:, None] * w).reshape(len(pts), -1, 3)
    dense = np.concatenate([dense, pts[:, -1:]], axis=1)
    T_camera_base = np.linalg.inv(np.asarray(T_world_camera)) @ T_world_base  # (4, 4) or (K, 4, 4)
    R, t = T_camera_base[..., :3, :3], T_camera_base[..., :3, 3]
    p_cam = np.einsum("...ij,...nj->...ni", R, dense) + t[..., None, :]
    dist = np.linalg.norm(p_cam, axis=-1)
    rise = np.maximum(0.0, p_cam[:, -1:, 1] - p_cam[:, :-1, 1]).mean(axis=1)
    cost = 10.0 * np.maximum(0.0, clearance_m - dist).sum(axis=1) + rise
    if hand in ("right", "left"):
        J = len(robot.arm_joints)
        joints_cam = np.einsum("...ij,...nj->...ni", R, pts) + t[..., None, :]  # (K, L, 3)
        elbow, wrist = joints_cam[:, J // 2], joints_cam[:, J // 2 + 1]
        shoulder = SHOULDER_IN_CAMERA_M * np.array([1.0 if hand == "right" else -1.0, 1.0, 1.0])
        d_robot = elbow - wrist
        d_human = shoulder - wrist
        cos = np.sum(d_robot * d_human, axis=-1) / (np.linalg.norm(d_robot, axis=-1) * np.linalg.norm(d_human, axis=-1) + 1e-9)
        cost = cost + FOREARM_WEIGHT * (1.0 - cos)
    if view is not None and actor is not None:
        masks = robot_masks(robot, q, T_world_base, T_world_camera, view, aperture_m)
        if masks is not None:
            cov, ratio = coverage_terms(masks, np.broadcast_to(actor, masks.shape))
            cost = cost + image_cost(cov, ratio)
    return cost, dist.min(axis=1)


def start_configuration(robot: Robot, T_world_base: np.ndarray, T_world_tool: np.ndarray, valid: np.ndarray,
                        T_world_camera: np.ndarray, settings: PlacementSettings, candidates: int = 4,
                        return_trajectory: bool = False, hand: str | None = None, view: ImageView | None = None):
    """The first-frame IK solution whose tracked trajectory looks most like a human arm.

    The `candidates` best-looking solutions of the first valid frame are each tracked through
    the clip (quickly: no batched re-solves where tracking is lost); the winner has the lowest
    mean look cost over every valid frame (up to LOOK_FRAMES), with each invalid frame costing 10,
    and is then
    solved in full (the trajectory returned with `return_trajectory`). With `view` the look cost
    includes how the robot's silhouette covers the human arm (`view.actor`, or the arm modelled
    from the target hand poses when the view has no mask); the report gives the winner's median
    coverage and area ratio on that grid.

    Returns:
        (q_start or None, report dict), and the winner's IKResult too with `return_trajectory`.
    """
    from embodiswap.robots.ik import solve_trajectory

    ranked = _rank_starts(robot, T_world_base, T_world_tool, valid, T_world_camera, settings, candidates, hand, view)
    if ranked is None:
        return (None, {"solutions": 0}, None) if return_trajectory else (None, {"solutions": 0})
    if return_trajectory:
        res = solve_trajectory(robot, np.linalg.inv(T_world_base) @ T_world_tool, valid, q_init=ranked.q)
        return ranked.q, ranked.info, res
    return ranked.q, ranked.info


@dataclass(frozen=True)
class _Scoring:
    """The frames a clip's trajectories are costed on, and the arm they are scored against."""

    frames: np.ndarray  # the valid frames
    look: np.ndarray  # the look cost's frames
    img: np.ndarray  # the image term's frames (a subset)
    actor: np.ndarray | None  # (T, h, w) the arm scored against (mask or model), or None without a view


@dataclass(frozen=True)
class _Ranked:
    """A start configuration chosen at one base: the winner and what the base screen reuses.

    Attributes:
        q: (J,) the winning first-frame configuration; info: its report; total: its cost.
        result: the winner's quick IKResult.
        tracked: the quick IKResult of every tracked candidate (the winner's among them).
        scoring: the frames they were costed on and the arm they were scored against (the same
            for every base of the clip: the screen and the refine search cost theirs on it).
    """

    q: np.ndarray
    info: dict
    total: float
    result: object
    tracked: tuple
    scoring: _Scoring


def _trajectory_cost(robot: Robot, T_world_base: np.ndarray, res, T_world_camera: np.ndarray,
                     settings: PlacementSettings, hand: str | None, view: ImageView | None,
                     sc: _Scoring) -> tuple[float, float, dict]:
    """The cost a tracked trajectory `res` is ranked by: the mean look cost over the frames
    `sc.look`, 10 x its invalid share of the valid frames, and with an actor the (weighted) image
    term over the frames `sc.img`. Returns (cost, the arm's smallest distance to the camera m, the image report:
    the median coverage and area ratio on the grid of the valid frames among `img`)."""
    look, img, actor = sc.look, sc.img, sc.actor
    cost, clearance = arm_look_cost(robot, res.joints[look], T_world_base, T_world_camera[look],
                                    settings.camera_clearance_m, hand)
    total = float(cost.mean() + 10.0 * (1.0 - res.valid[sc.frames].mean()))
    image = {}
    if actor is not None:
        masks = robot_masks(robot, res.joints[img], T_world_base, T_world_camera[img], view, view.apertures(img))
        if masks is not None:
            cov, ratio = coverage_terms(masks, actor[img])
            total += view.mean(image_cost(cov, ratio), img)
            ok = res.valid[img]
            if ok.any():
                image = {"image_coverage": round(float(np.median(cov[ok])), 4),
                         "image_area_ratio": round(float(np.median(ratio[ok])), 4),
                         "image_actor": "mask" if view.actor is not None else "model"}
    return total, float(clearance.min()), image


LOOK_FRAMES = 240
"""Frames (spread over the clip) a tracked trajectory's look cost is taken on, at most."""


def _scoring(robot: Robot, T_world_tool: np.ndarray, valid: np.ndarray, T_world_camera: np.ndarray,
             hand: str | None, view: ImageView | None) -> _Scoring:
    """The clip's `_Scoring`: its valid frames, the look cost's (up to LOOK_FRAMES) and the image
    term's (IMAGE_FRAMES of 20 spread), and the arm: the view's mask, else the modelled arm."""
    frames = np.flatnonzero(valid)
    sample = frames[spread(len(frames), 20)]
    img = sample[spread(len(sample), IMAGE_FRAMES)]
    # the look cost on every valid frame (up to LOOK_FRAMES): a link passing the camera between
    # 20 sampled frames went unseen (the kitchen clip, frames 54-65, as the head turns to the sink)
    look = frames[spread(len(frames), LOOK_FRAMES)]
    actor = None
    if view is not None:
        if view.actor is not None:
            actor = view.actor
        else:
            T_camera_hand = np.linalg.inv(T_world_camera) @ T_world_tool @ robot.T_tool_hand
            actor = np.zeros((len(T_world_tool), view.size[1], view.size[0]), bool)
            actor[img] = human_arm_masks(T_camera_hand[img], hand, view)
            actor[frames[0]] = human_arm_masks(T_camera_hand[frames[:1]], hand, view)[0]
    return _Scoring(frames, look, img, actor)


def _tracked_costs(robot: Robot, T_world_bases: np.ndarray, q_first: np.ndarray, T_world_tool: np.ndarray,
                   valid: np.ndarray, T_world_camera: np.ndarray, settings: PlacementSettings, hand: str | None,
                   view: ImageView | None, sc: _Scoring) -> list[tuple[float, float, dict, object]]:
    """Quick trajectories from first-frame configurations q_first (K, J) at bases T_world_bases
    (K, 4, 4), tracked together (`track_trajectories`), each with its `_trajectory_cost`:
    [(cost, camera clearance m, image report, IKResult)]."""
    from embodiswap.robots.ik import track_trajectories

    T_world_bases = np.asarray(T_world_bases, dtype=np.float64).reshape(-1, 4, 4)
    T_base_tool = np.linalg.inv(T_world_bases)[:, None] @ T_world_tool[None]
    out = []
    for T_wb, res in zip(T_world_bases, track_trajectories(robot, T_base_tool, valid, q_first)):
        total, clearance, image = _trajectory_cost(robot, T_wb, res, T_world_camera, settings, hand, view, sc)
        out.append((total, clearance, image, res))
    return out


def _ranked(q: np.ndarray, solutions: int, tried: list, best: int, sc: _Scoring) -> _Ranked:
    """The `_Ranked` of candidate `best` among `tried` (`_tracked_costs`' list)."""
    total, clearance, image, res = tried[best]
    info = {"solutions": int(solutions), "tried": len(tried), "cost": round(total, 4),
            "camera_clearance_m": round(clearance, 4), "ik_valid_fraction": round(float(res.valid[sc.frames].mean()), 4),
            **image}
    return _Ranked(q, info, total, res, tuple(t[-1] for t in tried), sc)


def _rank_starts(robot: Robot, T_world_base: np.ndarray, T_world_tool: np.ndarray, valid: np.ndarray,
                 T_world_camera: np.ndarray, settings: PlacementSettings, candidates: int, hand: str | None,
                 view: ImageView | None) -> _Ranked | None:
    """`start_configuration`'s choice without the final full solve, or None (no solution): IK's
    solutions on the first valid frame from random starts, the `candidates` of them with the
    lowest look cost there tracked through the clip (quick trajectories, no batched re-solves
    where tracking is lost; the winner is solved in full by the caller) and ranked by their cost."""
    from embodiswap.robots.ik import ik_solutions

    sc = _scoring(robot, T_world_tool, valid, T_world_camera, hand, view)
    sols = ik_solutions(robot, np.linalg.inv(T_world_base) @ T_world_tool[sc.frames[0]])
    if not len(sols):
        return None
    aperture0 = None if view is None else view.apertures(sc.frames[:1])
    cost0, _ = arm_look_cost(robot, sols, T_world_base, T_world_camera[sc.frames[0]], settings.camera_clearance_m, hand,
                             view=view, actor=None if sc.actor is None else sc.actor[sc.frames[0]], aperture_m=aperture0)
    order = np.argsort(cost0)[:candidates]
    tried = _tracked_costs(robot, np.repeat(T_world_base[None], len(order), axis=0), sols[order], T_world_tool, valid,
                           T_world_camera, settings, hand, view, sc)
    best = int(np.argmin([t[0] for t in tried]))  # the first of equal costs
    return _ranked(sols[order[best]], len(sols), tried, best, sc)


def _rank_bases(robot: Robot, T_world_bases: np.ndarray, q_first: np.ndarray, T_world_tool: np.ndarray,
                valid: np.ndarray, T_world_camera: np.ndarray, settings: PlacementSettings, hand: str | None,
                view: ImageView | None, sc: _Scoring) -> list[_Ranked]:
    """Other bases (K, 4, 4), each with one first-frame configuration q_first (K, J), tracked
    together and costed as `_rank_starts` costs its candidates, on its scoring `sc`: their `_Ranked`."""
    tried = _tracked_costs(robot, T_world_bases, q_first, T_world_tool, valid, T_world_camera, settings, hand, view, sc)
    return [_ranked(q, 1, [t], 0, sc) for q, t in zip(q_first, tried)]


def _screen_bases(robot: Robot, bases: list, ref: _Ranked, T_world_tool: np.ndarray, valid: np.ndarray,
                  T_world_camera: np.ndarray, settings: PlacementSettings, hand: str | None, view: ImageView):
    """Try other reaching base positions on the image, cheaply, and track the best few in full.

    `bases`: [(T_world_base, origin, yaw, offset from the start)], the first being the one `ref`
    was chosen at. Each tracked branch of `ref` is carried to every base by SCREEN_ITERATIONS
    damped least-squares steps on SCREEN_FRAMES of the image frames (the first valid frame
    first) and scored there as `_trajectory_cost` does (look cost, 10 per frame out of the IK
    bounds, image term) plus BASE_OFFSET_WEIGHT per metre of offset; a pair whose cost without
    the image term is more than IMAGE_TERM_MAX above the best such cost cannot win and is not
    drawn, nor is one whose cost without it already exceeds the FINALISTS-th best full cost
    (the image term is not negative). The FINALISTS best (base, branch) pairs of the other bases are then tracked from
    their branch's first-frame configuration and scored in full, against `ref`'s cost plus its
    own offset.

    Returns:
        ((T_world_base, origin, yaw, offset), _Ranked) of a better base, or None; and a report.
    """
    from embodiswap.robots.ik import numpy_chain, pose_error, refine

    ik = robot.spec.ik
    bound = np.array([ik.max_position_error_m, ik.max_orientation_error_rad])
    img = ref.scoring.img
    S = img[spread(len(img), SCREEN_FRAMES)]
    seeds = np.stack([res.joints[S] for res in ref.tracked])  # (B, s, J)
    B, n, J = seeds.shape
    P = len(bases)
    T_base_tool = np.stack([np.linalg.inv(b[0]) @ T_world_tool[S] for b in bases])  # (P, s, 4, 4)
    T_rows = np.broadcast_to(T_base_tool[:, None], (P, B, n, 4, 4)).reshape(-1, 4, 4)
    q = refine(robot, np.broadcast_to(seeds[None], (P, B, n, J)).reshape(-1, J), T_rows, SCREEN_ITERATIONS, ik)
    err = np.nan_to_num(pose_error(numpy_chain(robot).fk(q), T_rows), nan=np.inf)
    solved = np.all(err <= bound, axis=-1).reshape(P, B, n)
    q = q.reshape(P, B, n, J)
    cams = np.broadcast_to(T_world_camera[S][None], (B, n, 4, 4)).reshape(-1, 4, 4)
    aperture = view.apertures(S)
    aperture = None if aperture is None else np.tile(aperture, B)
    ref_actor = ref.scoring.actor
    actor = np.broadcast_to(ref_actor[S][None], (B, n) + ref_actor.shape[1:]).reshape((-1,) + ref_actor.shape[1:])
    # the cost without the image term first (cheap); a pair more than IMAGE_TERM_MAX (the image term's
    # range) above the best of those cannot win, and is not drawn
    # every base's rows in one call (arm_look_cost takes a base pose per row)
    T_wb_rows = np.repeat(np.stack([b[0] for b in bases]), B * n, axis=0)
    look, _ = arm_look_cost(robot, q.reshape(-1, J), T_wb_rows, np.tile(cams, (P, 1, 1)), settings.camera_clearance_m, hand)
    offset = np.array([b[3] for b in bases])
    cost = look.reshape(P, B, n).mean(axis=2) + 10.0 * (1.0 - solved.mean(axis=2)) + BASE_OFFSET_WEIGHT * offset[:, None]
    drawn = cost <= cost.min() + IMAGE_TERM_MAX
    full = np.where(drawn, cost, np.inf)  # with the image term where drawn

    def draw(pairs: np.ndarray) -> bool:
        """Add the image term to the cost of (base, branch) pairs (k, 2); False without meshes."""
        ps, bs = pairs[:, 0], pairs[:, 1]
        sel = (bs[:, None] * n + np.arange(n)).reshape(-1)  # the pairs' rows of cams/actor
        masks = robot_masks(robot, q[ps, bs].reshape(-1, J), np.repeat(np.stack([bases[p][0] for p in ps]), n, axis=0),
                            cams[sel], view, None if aperture is None else aperture[sel])
        if masks is None:
            return False
        image = image_cost(*coverage_terms(masks, actor[sel])).reshape(len(pairs), n)
        for i, (p, b) in enumerate(pairs):
            full[p, b] = cost[p, b] + view.mean(image[i], S)
        return True

    # the reference base's branches (reported), then the other bases' pairs that can be finalists
    # (their first frame reached) in order of their cost without the image term, a chunk at a
    # time, until that cost exceeds the FINALISTS-th best full cost so far: the image term is not
    # negative, so no pair after can be a finalist (it is not drawn)
    ref_rows = np.flatnonzero(drawn[0])
    meshes = not len(ref_rows) or draw(np.stack([np.zeros_like(ref_rows), ref_rows], axis=1))
    can = drawn & solved[:, :, 0]
    can[0] = False
    flat = np.argsort(np.where(can, cost, np.inf), axis=None, kind="stable")[: int(can.sum())]
    pending = np.stack(np.unravel_index(flat, cost.shape), axis=1)
    full[1:][~can[1:]] = np.inf  # the other bases' pairs that cannot be finalists (the reference's stay)
    i = 0
    while meshes and i < len(pending):
        done = np.sort(full[tuple(pending[:i].T)]) if i else np.zeros(0)
        if len(done) >= FINALISTS and cost[tuple(pending[i])] > done[FINALISTS - 1]:
            break
        meshes = draw(pending[i:i + SCREEN_CHUNK])
        i += SCREEN_CHUNK
    if meshes:
        full[tuple(pending[i:].T)] = np.inf  # not drawn: cannot be a finalist
    cost = full
    ref_total = ref.total + BASE_OFFSET_WEIGHT * bases[0][3]
    info = {"bases": int(P), "branches": int(B), "frames": int(n), "reference_cost": round(ref_total, 4),
            "reference_screen_cost": round(float(cost[0].min()), 4)}
    # the best (base, branch) pairs of the other bases whose first frame the branch reaches
    order = [(p, b) for p, b in zip(*np.unravel_index(np.argsort(cost, axis=None, kind="stable"), cost.shape))
             if p != 0 and solved[p, b, 0] and np.isfinite(cost[p, b])]
    finals, winner = [], None
    picks = order[:FINALISTS]
    ranked = [] if not picks else _rank_bases(robot, np.stack([bases[p][0] for p, _ in picks]),
                                              np.stack([q[p, b, 0] for p, b in picks]), T_world_tool, valid,
                                              T_world_camera, settings, hand, view, ref.scoring)
    for (p, b), r in zip(picks, ranked):
        total = r.total + BASE_OFFSET_WEIGHT * bases[p][3]
        finals.append({"base": int(p), "branch": int(b), "screen_cost": round(float(cost[p, b]), 4), "cost": round(total, 4)})
        if total < ref_total and (winner is None or total < winner[0]):
            winner = (total, p, r)
    info["finalists"] = finals
    info["chosen"] = 0 if winner is None else int(winner[1])
    return (None if winner is None else (bases[winner[1]], winner[2])), info
