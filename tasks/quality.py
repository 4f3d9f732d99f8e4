"""quality: each stage's error against the source's ground truth (synthetic clips, HOI4D).

Measured per clip and stored in its `quality` attribute:
- gripper pose from the estimated keypoints against the pose from the true keypoints (mm, deg);
- the robot mask of the composite against a render at the true pose (IoU), on a few frames;
- inpainting inside the true body mask against the true background (PSNR, dB);
- labels against labels made from the true poses (translation mm, rotation deg);
- the camera poses (relative to the first frame) against the true ones (deg, mm).
With the `annotations` backends these are (near) exact; with real backends they measure them.
Every clip, with ground truth or not, gets how well the robot takes the human arm's place:
`robot_actor_coverage` (share of the dominant arm's mask the robot covers) and
`robot_actor_area_ratio` (robot area over that mask's), medians over the IK-valid frames, and
the frames where the robot is more than `OVERSIZE_RATIO` times the arm's area
(`robot_actor_oversize_frames`: a link passing in front of the camera, which the medians hide).
With `quality.hands_left` (auto: real-video runs, whose hands backend is `mediapipe`), also
whether the actor is gone: the hand detector (the `mediapipe` backend as the hands step runs it:
the whole frame, crops where it finds none) on every valid composite frame, and a hand counted as
left when at least half of its keypoints lie on the actor's place (`segment/mask` grown by
`HANDS_LEFT_GROW` of the frame width) and fewer than half on the robot: `hands_left_share` of the
valid frames, and the frames. A detection elsewhere is the detector's on the untouched scene.
"""

from __future__ import annotations

import numpy as np

from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.robot_io import robot_for, robot_identity

STEP = "quality"
VERSION = "5"  # 5: robot_actor_oversize_frames; 4: hands_left_boxes, where each hand left was found (the contact sheet draws them)
UPSTREAM = ("blend", "labels", "camera", "segment")
OUTPUTS = ""
IOU_FRAMES = 6  # render-at-true-pose costs an IK solve and a render per frame: a sample is enough


OVERSIZE_RATIO = 3.0
"""A valid frame whose robot covers more than this times the dominant arm's area is listed in
`robot_actor_oversize_frames` (the placement's goal is at most 1.5 times, as a median)."""

HANDS_LEFT_GROW = 0.025
"""The actor's place, for hands left: its mask grown by this share of the frame width (16 px at
640: motion blur and the mask's soft edge)."""


def settings_of(settings) -> dict:
    return {"robot": robot_identity(settings.robot), "retarget": settings.retarget.model_dump(),
            "labels": settings.labels.model_dump(), "renderer": settings.render.renderer,
            "hands_left": looks_for_hands_left(settings)}


def looks_for_hands_left(settings) -> bool:
    mode = settings.quality.hands_left
    return mode == "on" or (mode == "auto" and settings.hands.name == "mediapipe")


def left_hand_boxes(detections: list, actor_place: np.ndarray, robot: np.ndarray) -> list[list[list[int]]]:
    """Per frame, the boxes [x0, y0, x1, y1] (pixels, the keypoints' extent) of the detected hands
    left where the actor was (see the module docstring); [] where none is.

    Args:
        detections: per frame, the detector's hands (each with `uv` (21, 2) pixels).
        actor_place: (N, H, W) bool, the actor's mask grown; robot: (N, H, W) bool, the robot's.
    """
    out = []
    for dets, place, rob in zip(detections, actor_place, robot):
        H, W = place.shape
        boxes = []
        for d in dets:
            u = np.clip(np.round(d.uv).astype(int), 0, [W - 1, H - 1])
            if place[u[:, 1], u[:, 0]].mean() >= 0.5 and rob[u[:, 1], u[:, 0]].mean() < 0.5:
                boxes.append([int(u[:, 0].min()), int(u[:, 1].min()), int(u[:, 0].max()), int(u[:, 1].max())])
        out.append(boxes)
    return out


def hands_left(ctx: StepContext) -> dict:
    """`hands_left_share` of the valid composite frames, `hands_left_frames` and `hands_left_boxes`
    ([t, x0, y0, x1, y1] per hand left, pixels: where the contact sheet draws them) (module
    docstring); {"hands_left_share": None, "hands_left_note": why} where the detector cannot run."""
    import cv2

    from embodiswap.models.hands.mediapipe import MediaPipeHands, MissingModelError
    from embodiswap.models.protocols import ClipFrames

    clip = ctx.clip
    info = clip.info
    valid = ctx.read("composite/valid").astype(bool)
    if info.K is None or not valid.any() or not clip.has_array("segment/mask"):
        return {"hands_left_share": None, "hands_left_note": "no valid composite frame, intrinsics or actor mask"}
    # any hand left counts, one hanging down too: its crop pass runs where the whole frame finds no hand at all
    detector = MediaPipeHands(max_finger_angle_deg=180.0, mirror_pass=False)  # finding hands, not which they are
    r = max(1, round(HANDS_LEFT_GROW * info.size[0]))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    left: list[int] = []
    boxes: list[list[int]] = []
    try:
        for sel in ctx.chunks():
            idx = np.arange(sel.start, sel.stop)[valid[sel]]
            if not len(idx):
                continue
            rel = idx - sel.start
            rgb = ctx.read("composite/rgb", frames=sel)[rel]
            place = np.stack([cv2.dilate(m.astype(np.uint8), kernel) > 0 for m in ctx.read("segment/mask", frames=sel)[rel]])
            robot = ctx.read("render/mask", frames=sel)[rel].astype(bool)
            found = detector.detect(ClipFrames(clip.id, rgb, np.asarray(info.K, dtype=np.float64), info.fps))
            for t, frame_boxes in zip(idx, left_hand_boxes(found, place, robot)):
                if frame_boxes:
                    left.append(int(t))
                    boxes += [[int(t), *b] for b in frame_boxes]
    except (MissingModelError, ImportError) as exc:
        return {"hands_left_share": None, "hands_left_note": str(exc).split(". ")[0]}
    return {"hands_left_share": round(len(left) / int(valid.sum()), 4), "hands_left_frames": left,
            "hands_left_boxes": boxes, "hands_left_checked": int(valid.sum())}


def pose_errors(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (deg) differences between pose arrays (N, 4, 4)."""
    from embodiswap.robots.geometry import geodesic_deg

    dt = np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=-1)
    return dt, geodesic_deg(T_a[:, :3, :3], T_b[:, :3, :3])


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Peak signal-to-noise ratio (dB) of uint8 pixel sets; inf when identical."""
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)) if a.size else 0.0
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def _stat(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return round(float(np.median(x)), 4) if x.size else None


def coverage_stats(robot_mask: np.ndarray, actor_mask: np.ndarray, frames: np.ndarray) -> dict:
    """How well the robot takes the actor's place: medians over `frames` with an actor.

    Args:
        robot_mask: (T, H, W) bool rendered robot.
        actor_mask: (T, H, W) bool the actor's pixels the robot replaces (the dominant arm).
        frames: (T,) bool frames to count (IK valid).

    Returns:
        robot_actor_coverage: median |robot & actor| / |actor| (1: the robot hides the whole arm);
        robot_actor_area_ratio: median |robot| / |actor|; coverage_frames: frames counted;
        robot_actor_oversize_frames: those of them where |robot| > OVERSIZE_RATIO |actor|.
    """
    return coverage_from_counts(*frame_overlaps(robot_mask, actor_mask), frames)


def frame_overlaps(robot_mask: np.ndarray, actor_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame pixel counts of a chunk: actor area, robot-actor overlap, robot area, each (n,)."""
    n = len(actor_mask)
    act = actor_mask.reshape(n, -1).sum(axis=1)
    inter = np.logical_and(robot_mask, actor_mask).reshape(n, -1).sum(axis=1)
    area = robot_mask.reshape(n, -1).sum(axis=1)
    return act, inter, area


def coverage_from_counts(act: np.ndarray, inter: np.ndarray, area: np.ndarray, frames: np.ndarray) -> dict:
    """`coverage_stats` from the per-frame counts of `frame_overlaps` (the clip read chunk by chunk)."""
    use = np.asarray(frames, bool) & (act > 0)
    if not use.any():
        return {"robot_actor_coverage": None, "robot_actor_area_ratio": None, "coverage_frames": 0,
                "robot_actor_oversize_frames": []}
    idx = np.flatnonzero(use)
    a = act[idx].astype(np.float64)
    ratio = area[idx].astype(np.float64) / a
    return {"robot_actor_coverage": round(float(np.median(inter[idx].astype(np.float64) / a)), 4),
            "robot_actor_area_ratio": round(float(np.median(ratio)), 4), "coverage_frames": int(use.sum()),
            "robot_actor_oversize_frames": idx[ratio > OVERSIZE_RATIO].tolist()}


def camera_errors(T_world_camera_est: np.ndarray, T_world_camera_true: np.ndarray) -> dict:
    """Camera motion error: each frame's pose relative to the first, estimated against true.

    The estimate's world is its own (VO's is the first camera), so poses are compared relative
    to frame 0: rotation geodesic (deg, median and max) and translation (mm, median).
    """
    rel_e = np.linalg.inv(T_world_camera_est[0]) @ T_world_camera_est
    rel_t = np.linalg.inv(T_world_camera_true[0]) @ T_world_camera_true
    dt, dr = pose_errors(rel_e, rel_t)
    motion = pose_errors(rel_t, np.tile(np.eye(4), (len(rel_t), 1, 1)))[1]
    return {"camera_rot_err_deg": _stat(dr), "camera_rot_err_max_deg": round(float(dr.max()), 4) if len(dr) else None,
            "camera_trans_err_mm": _stat(dt * 1000), "camera_true_rotation_max_deg": round(float(motion.max()), 4) if len(motion) else None}


def compute(ctx: StepContext) -> dict:
    from embodiswap.robots import retarget as rt
    from embodiswap.tasks.labels import compute_labels, lookahead_frames

    clip = ctx.clip
    actor_name = "segment/dominant_mask" if clip.has_array("segment/dominant_mask") else "segment/mask"
    counts = [frame_overlaps(ctx.read("render/mask", frames=sel), ctx.read(actor_name, frames=sel)) for sel in ctx.chunks()]
    act, inter, area = (np.concatenate([c[i] for c in counts]) if counts else np.zeros(0, np.int64) for i in range(3))
    cover = coverage_from_counts(act, inter, area, ctx.read("ik/valid"))
    if looks_for_hands_left(ctx.settings):
        cover.update(hands_left(ctx))
    if not clip.has_array("annotations/keypoints_3d"):
        return {"quality": cover}
    info = clip.info
    robot = robot_for(ctx.settings.robot)
    s = ctx.settings
    true_valid = ctx.read("annotations/hand_valid")
    res = rt.retarget_hand(ctx.read("annotations/keypoints_3d").astype(np.float64), info.hand, true_valid,
                           aperture_range_m=robot.gripper.aperture_range_m, smoothing=s.retarget, fps=info.fps)
    T_true, ap_true, true_valid = res.T_camera_hand, res.aperture_m, res.valid
    T_est = ctx.read("retarget/gripper_pose")
    est_valid = ctx.read("retarget/valid")
    both = true_valid & est_valid
    dt, dr = pose_errors(T_est[both], T_true[both]) if both.any() else (np.array([]), np.array([]))
    out: dict = {
        "frames": int(len(both)), "hand_frames_true": int(true_valid.sum()), "hand_frames_found": int(est_valid.sum()),
        "gripper_pos_err_mm": _stat(dt * 1000), "gripper_rot_err_deg": _stat(dr),
    }

    if clip.has_array("annotations/background_rgb"):  # PSNR inside the true mask, summed chunk by chunk
        sq, n = 0.0, 0
        for sel in ctx.chunks():
            gt_mask = ctx.read("annotations/mask", frames=sel)
            if gt_mask.any():
                d = ctx.read("inpaint/rgb", frames=sel)[gt_mask].astype(np.float64) - \
                    ctx.read("annotations/background_rgb", frames=sel)[gt_mask].astype(np.float64)
                sq, n = sq + float(np.sum(d * d)), n + d.size
        mse = sq / n if n else 0.0
        out["inpaint_psnr_db"] = (float("inf") if mse == 0 else round(float(10 * np.log10(255.0**2 / mse)), 2)) if n else None

    # Labels from the true poses, through the same code path.
    T_world_camera_true = ctx.read("annotations/camera_pose")
    k = lookahead_frames(info.action, info.fps, s.labels.lookahead_s)
    ik_valid = ctx.read("ik/valid")
    lab_true, v_true, _ = compute_labels(T_world_camera_true @ T_true, true_valid, ik_valid, k)
    lab_est, v_est = ctx.read("labels/relative_pose"), ctx.read("labels/valid")
    lv = v_true & v_est
    if lv.any():
        from embodiswap.robots.geometry import label_to_pose

        lt, lr = pose_errors(label_to_pose(lab_est[lv].astype(np.float64)), label_to_pose(lab_true[lv].astype(np.float64)))
        out["label_trans_err_mm"], out["label_rot_err_deg"] = _stat(lt * 1000), _stat(lr)
    out["label_valid_true"], out["label_valid_est"] = int(v_true.sum()), int(v_est.sum())

    out["robot_mask_iou"] = _mask_iou_at_true_pose(ctx, robot, T_true, ap_true, true_valid & ik_valid)
    out.update(camera_errors(ctx.read("camera/pose"), T_world_camera_true))
    out.update(cover)
    return {"quality": out}


def _mask_iou_at_true_pose(ctx: StepContext, robot, T_camera_gripper_true: np.ndarray, aperture_true: np.ndarray,
                           frames_ok: np.ndarray) -> float | None:
    """Mean IoU of the rendered robot mask against the robot rendered at the true pose."""
    from embodiswap.robots.camera import PinholeCamera
    from embodiswap.robots.render import RobotRenderer

    idx = np.flatnonzero(frames_ok)
    if idx.size == 0:
        return None
    idx = idx[np.linspace(0, idx.size - 1, min(IOU_FRAMES, idx.size)).round().astype(int)]
    info = ctx.clip.info
    T_world_camera = ctx.read("camera/pose")
    T_world_camera_true = ctx.read("annotations/camera_pose")
    T_world_base = np.asarray(ctx.clip.attrs["ik_base_pose"])
    q = _joints_at_true_pose(ctx, robot, T_camera_gripper_true, T_world_camera_true, T_world_base)[idx]
    W, H = info.size
    renderer = RobotRenderer(robot, PinholeCamera(np.asarray(info.K), W, H), renderer=ctx.settings.render.renderer)
    ious = []
    try:
        for j, t in enumerate(idx):
            _, _, m_true = renderer.render(q[j], float(aperture_true[t]), T_world_base, T_world_camera_true[t])
            m_est = ctx.read("render/mask", frames=slice(int(t), int(t) + 1))[0]
            union = np.logical_or(m_true, m_est).sum()
            ious.append(1.0 if union == 0 else np.logical_and(m_true, m_est).sum() / union)
    finally:
        renderer.close()
    return round(float(np.mean(ious)), 4)


def _joints_at_true_pose(ctx: StepContext, robot, T_camera_gripper_true, T_world_camera_true, T_world_base) -> np.ndarray:
    """The joint trajectory the ik step would solve for the true gripper poses.

    IK is deterministic, so where the estimated poses are the true ones (the `annotations`
    backends) this is exactly `ik/joints`; otherwise the true trajectory is solved the same way
    (placement kept), so the comparison measures the perception error, not an IK branch flip.
    """
    from embodiswap.robots.ik import solve_trajectory, torch_threads

    T_est, v_est = ctx.read("retarget/gripper_pose"), ctx.read("retarget/valid")
    T_wc_est = ctx.read("camera/pose")
    v_true = np.all(np.isfinite(T_camera_gripper_true.reshape(len(T_camera_gripper_true), -1)), axis=1)
    same = np.array_equal(v_est, v_true) and np.array_equal(T_est[v_est], T_camera_gripper_true[v_true]) \
        and np.array_equal(T_wc_est, T_world_camera_true)
    if same:
        return ctx.read("ik/joints")
    T_base_tool = np.linalg.inv(T_world_base) @ robot.tool_from_hand(T_world_camera_true @ T_camera_gripper_true)
    with torch_threads(1):
        return solve_trajectory(robot, T_base_tool, v_true).joints


task = make_task(STEP, compute, OUTPUTS)
