"""labels: pair each frame with the relative future gripper pose (PAPER.md sections 4 and 6).

For frame n and look-ahead k (per action, in seconds, from settings), m = n + k:
- `labels/relative_pose` (T, 9) float32: T_rel = inv(T_world_gripper[n]) @ T_world_gripper[m],
  its translation (metres, in the current gripper frame) and the 6D of its rotation. Poses are
  taken in the world frame (camera pose times the camera-frame gripper pose), so head motion
  between n and m does not leak into the label.
- `labels/proprio` (T, 4, 4) float64: the current gripper pose T_camera_gripper[n].
- `labels/location` (T, 3) float32: the action location in the current camera frame: the
  target point for place and pour (pour with seeded Gaussian noise, as in the paper); zeros
  as the paper's placeholder for open, close and cut (`labels_location` attribute says which).
- `labels/start` (T, 3) float32: where the action began, in the current camera frame: the gripper's
  position at the clip's first labelled frame (zeros if it has none; `labels_start_frame`). A
  closed loop knows it as the gripper's position when the episode started; the policy's
  "progress" inputs read it in place of the placeholder location of open, close and cut, so the
  probe sees how far the motion has come (`models.policy.probe.InputMode.START`).
- `labels/valid` (T,) bool and `labels/reason` (T,) uint8 (codes in the `labels_reasons`
  attribute): a label is valid only if m lies in the clip, both n and m have a hand and a
  reachable, accurate IK solution, and frame n's composite is valid (blend: the robot not nearer
  the camera than `render.min_camera_distance_m`).

The clip's attributes give the yield as a user reads it: `labels_valid_of_possible`, the share
of the frames that can have a label (a hand now and at the look-ahead, inside the clip and the
action's span: only IK, or the robot at the camera, can still refuse them) that have one, and `ik_valid_of_hand_frames`, the
share of the frames with a hand that the robot reaches.
"""

from __future__ import annotations

import numpy as np

from embodiswap.robots.geometry import relative_pose_label
from embodiswap.tasks.base import StepContext, make_task

STEP = "labels"
VERSION = "4"  # 2: labels/start; 3: the yield of the frames that can have a label (attributes); 4: no label where the composite shows the robot at the camera
UPSTREAM = ("retarget", "ik", "camera", "blend")
OUTPUTS = "labels"
USES_BOUNDARY = True  # the clip's Therblig span (boundaries.json) is part of this step's key (tasks/dag.py)

REASONS = ("ok", "future beyond the clip", "no hand now", "no hand in the future", "IK invalid now", "IK invalid in the future",
           "before the action starts", "after the action ends", "future beyond the action's end",
           "robot at the camera now")
TARGET_ACTIONS = ("place", "pour")


def settings_of(settings) -> dict:
    return settings.labels.model_dump()


def lookahead_frames(action: str, fps: float, lookahead_s: dict[str, float]) -> int:
    """Look-ahead in frames (at least 1) for an action at a frame rate."""
    if action not in lookahead_s:
        raise ValueError(f"no look-ahead is set for action {action!r}; set labels.lookahead_s.{action} (seconds)")
    return max(1, int(round(lookahead_s[action] * fps)))


def compute_labels(T_world_gripper: np.ndarray, hand_valid: np.ndarray, ik_valid: np.ndarray, k: int,
                   span: tuple[int, int] | None = None, at_camera: np.ndarray | None = None):
    """Relative-pose labels with their validity and reason codes (pure).

    Args:
        T_world_gripper: (T, 4, 4) gripper poses in the world frame.
        hand_valid: (T,) a hand was found.
        ik_valid: (T,) the robot reached the pose.
        k: look-ahead in frames.
        span: the action's Therblig boundary (start, end), frames, both included; frames outside
            it, and frames whose future lies after its end, get no label (reasons 6-8, which
            take precedence). None: the whole clip.
        at_camera: (T,) frames whose composite is not valid though the robot is posed (it comes
            nearer the camera than `render.min_camera_distance_m`): their image is no input, so
            they get no label (reason 9, the last to count). None: none.

    Returns:
        relative_pose (T, 9) float32, valid (T,) bool, reason (T,) uint8 (index into REASONS).
    """
    T = T_world_gripper.shape[0]
    rel = np.zeros((T, 9), dtype=np.float32)
    rel[:, 3] = rel[:, 7] = 1.0  # the identity's 6D where no label exists
    reason = np.zeros(T, dtype=np.uint8)
    n = np.arange(T)
    m = n + k
    inside = m < T
    mm = np.minimum(m, T - 1)
    checks = [(~inside, 1), (~hand_valid[n], 2), (~hand_valid[mm], 3), (~ik_valid[n], 4), (~ik_valid[mm], 5)]
    if at_camera is not None:
        checks.append((np.asarray(at_camera, bool), 9))
    for bad, code in reversed(checks):  # the first failing reason in REASONS order wins
        reason[bad] = code
    if span is not None:
        start, end = span
        reason[(m > end) & (n >= start) & (n <= end)] = 8
        reason[n > end] = 7
        reason[n < start] = 6
    valid = reason == 0
    if valid.any():
        rel[valid] = relative_pose_label(T_world_gripper[n[valid]], T_world_gripper[m[valid]]).astype(np.float32)
    return rel, valid, reason


def seen_from_cameras(p_world: np.ndarray, T_camera_world: np.ndarray) -> np.ndarray:
    """(T, 3) float64: one world point in each frame's camera frame (pure)."""
    return np.einsum("tij,j->ti", T_camera_world, np.append(np.asarray(p_world, np.float64), 1.0))[:, :3]


def start_point(T_world_gripper: np.ndarray, valid: np.ndarray, T_camera_world: np.ndarray) -> tuple[np.ndarray, int | None]:
    """(T, 3) the gripper's position at the first valid frame, in each frame's camera frame
    (``T_camera_world``: the inverse camera poses), and that frame (zeros and None without a
    valid frame; pure)."""
    T = T_world_gripper.shape[0]
    idx = np.flatnonzero(valid)
    if not len(idx):
        return np.zeros((T, 3), np.float32), None
    return seen_from_cameras(T_world_gripper[idx[0], :3, 3], T_camera_world).astype(np.float32), int(idx[0])


def compute(ctx: StepContext) -> dict:
    info = ctx.clip.info
    s = ctx.settings.labels
    T_camera_gripper = ctx.read("retarget/gripper_pose")
    T_world_camera = ctx.read("camera/pose")
    T_world_gripper = T_world_camera @ T_camera_gripper
    k = lookahead_frames(info.action, info.fps, s.lookahead_s)
    boundary = ctx.job.source.get("boundary")  # {"start", "end"} from boundaries.json, or None (whole clip)
    span = None
    if boundary is not None:
        span = (int(boundary["start"]), int(boundary["end"]))
        if span[1] >= info.num_frames:
            raise ValueError(f"boundaries.json: clip {ctx.clip.id} ends at frame {span[1]} but has frames 0..{info.num_frames - 1}; "
                             f"set its end to at most {info.num_frames - 1} (embodiswap boundaries, or the dashboard's clip page)")
    hand = np.asarray(ctx.read("retarget/valid"), bool)
    ik_valid = np.asarray(ctx.read("ik/valid"), bool)
    # the composite is the label's input: where blend found the robot at the camera, no label
    at_camera = hand & ik_valid & ~np.asarray(ctx.read("composite/valid"), bool)
    rel, valid, reason = compute_labels(T_world_gripper, hand, ik_valid, k, span, at_camera)
    T_camera_world = np.linalg.inv(T_world_camera)

    T = rel.shape[0]
    location = np.zeros((T, 3), dtype=np.float32)
    kind = "placeholder"
    if info.action in TARGET_ACTIONS and ctx.clip.has_array("annotations/target_point"):
        p_cam = seen_from_cameras(ctx.read("annotations/target_point"), T_camera_world)
        sigma = s.location_noise_m.get(info.action, 0.0)
        if sigma > 0:
            rng = np.random.default_rng([s.noise_seed, int.from_bytes(ctx.clip.id.encode()[:8].ljust(8, b"\0"), "little")])
            p_cam = p_cam + rng.normal(0.0, sigma, size=p_cam.shape)
            kind = f"target + noise {sigma} m"
        else:
            kind = "target"
        location = p_cam.astype(np.float32)
    ctx.write("labels/relative_pose", rel)
    ctx.write("labels/proprio", T_camera_gripper.astype(np.float64))
    start, start_frame = start_point(T_world_gripper, valid, T_camera_world)
    ctx.write("labels/location", location)
    ctx.write("labels/start", start)
    ctx.write("labels/valid", valid)
    ctx.write("labels/reason", reason)
    # the frames that can have a label: a hand now and at the look-ahead, inside the clip (and the
    # action's span); only the robot's reach (IK, or the arm at the camera) stands between them and a label
    possible = np.isin(reason, (0, 4, 5, 9))
    return {"labels_possible_frames": int(possible.sum()),
            "labels_valid_of_possible": float(valid[possible].mean()) if possible.any() else None,
            "ik_valid_of_hand_frames": float(ik_valid[hand].mean()) if hand.any() else None,
            "labels_lookahead_frames": k, "labels_location": kind, "labels_reasons": list(REASONS),
            "labels_boundary": list(span) if span is not None else None, "labels_start_frame": start_frame,
            "labels_valid_fraction": float(valid.mean()) if T else 0.0}


task = make_task(STEP, compute, OUTPUTS)
