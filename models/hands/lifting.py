"""Hand geometry shared by the hand backends: 2D-to-metric-3D lifting, handedness, tracking.

Pure numpy/OpenCV on arrays; nothing here knows which detector made the keypoints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from embodiswap.models.protocols import HandTrack
from embodiswap.robots.geometry import INDEX_MCP, MIDDLE_MCP, PINKY_MCP, WRIST, palm_cross

# joints beyond the knuckles of the four fingers: they curl towards the palm side
FINGER_JOINTS = (6, 7, 8, 10, 11, 12, 14, 15, 16, 18, 19, 20)


def project(points_3d: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection of (..., 3) camera-frame points to (..., 2) pixels."""
    p = points_3d @ np.asarray(K, dtype=np.float64).T
    return p[..., :2] / p[..., 2:3]


def backproject(uv: np.ndarray, depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 2) pixels at depths (...,) metres along the optical axis -> (..., 3) camera frame."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x = (uv[..., 0] - cx) / fx * depth_m
    y = (uv[..., 1] - cy) / fy * depth_m
    return np.stack([x, y, depth_m], axis=-1)


PALM_KNUCKLES = (INDEX_MCP, MIDDLE_MCP, 13, PINKY_MCP)


def solve_translation(world: np.ndarray, uv: np.ndarray, K: np.ndarray, R: np.ndarray | None = None) -> np.ndarray:
    """Translation t (3,) such that K (R @ world_i + t) projects onto uv_i, in least squares.

    With the rotation fixed the projection equations are linear in t:
    fx t_x - (u - cx) t_z = (u - cx) Z - fx X, and the same for y.
    """
    P = world @ (np.eye(3) if R is None else R).T
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    du, dv = uv[:, 0] - cx, uv[:, 1] - cy
    n = len(P)
    A = np.zeros((2 * n, 3))
    b = np.zeros(2 * n)
    A[:n, 0], A[:n, 2], b[:n] = fx, -du, du * P[:, 2] - fx * P[:, 0]
    A[n:, 1], A[n:, 2], b[n:] = fy, -dv, dv * P[:, 2] - fy * P[:, 1]
    return np.linalg.lstsq(A, b, rcond=None)[0]


@dataclass(frozen=True)
class Lift:
    """One hand lifted to the camera frame.

    Attributes:
        keypoints_3d: (21, 3) metres, camera frame.
        R: (3, 3) rotation of the world landmarks into the camera frame.
        t: (3,) translation, metres.
        reprojection_px: mean distance between the projected fit and the 2D keypoints.
    """

    keypoints_3d: np.ndarray
    R: np.ndarray
    t: np.ndarray
    reprojection_px: float


def lift_to_camera(
    uv: np.ndarray,
    world_m: np.ndarray,
    K: np.ndarray,
    *,
    refine_rotation: bool = True,
    max_rotation_deg: float = 60.0,
    snap_to_2d: bool = True,
) -> Lift:
    """Place a metric hand-centred 3D hand (MediaPipe's world landmarks) in the camera frame.

    The world landmarks are roughly camera-aligned, so the translation is first solved with
    the rotation fixed to identity (linear, never flips); then `cv2.solvePnP` refines rotation
    and translation from there, kept only if it stays in front of the camera, turns less than
    `max_rotation_deg` and reprojects better.

    Args:
        uv: (21, 2) keypoints, pixels.
        world_m: (21, 3) metric hand shape, metres, any origin.
        K: (3, 3) intrinsics.
        refine_rotation: run the PnP refinement.
        max_rotation_deg: reject PnP solutions that rotate the shape more than this.
        snap_to_2d: keep each keypoint's fitted depth but move it onto its 2D ray, so the
            3D keypoints reproject exactly onto the detections (the robot then lands where the
            hand is seen; the fitted shape decides only depth).
    """
    uv = np.asarray(uv, dtype=np.float64)
    world = np.asarray(world_m, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    R = np.eye(3)
    t = solve_translation(world, uv, K)

    def error(R_: np.ndarray, t_: np.ndarray) -> float:
        P = world @ R_.T + t_
        if (P[:, 2] <= 1e-3).any():
            return np.inf
        return float(np.linalg.norm(project(P, K) - uv, axis=1).mean())

    err = error(R, t)
    if refine_rotation and np.isfinite(err):
        ok, rvec, tvec = cv2.solvePnP(
            world, uv, K, None, rvec=np.zeros((3, 1)), tvec=t.reshape(3, 1).copy(),
            useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE,
        )  # fmt: skip
        if ok:
            R2 = cv2.Rodrigues(rvec)[0]
            angle = np.degrees(np.linalg.norm(rvec))
            err2 = error(R2, tvec.ravel())
            if angle <= max_rotation_deg and err2 < err:
                R, t, err = R2, tvec.ravel(), err2
    P = world @ R.T + t
    if snap_to_2d and np.isfinite(err):
        P = backproject(uv, np.maximum(P[:, 2], 1e-3), K)
    return Lift(P.astype(np.float64), R, t, err)


def chirality(points_3d: np.ndarray) -> float:
    """Handedness from 3D shape: > 0 for a right hand, < 0 for a left hand, near 0 if unsure.

    The palm normal n = (index_mcp - wrist) x (pinky_mcp - wrist) points out of the palm for a
    right hand and out of the back for a left hand (a reflection swaps them), and the finger
    joints curl towards the palm. So the sign of the fingers' mean offset along n tells the
    hand whatever its rotation; the value is that offset over the palm size (a flat hand is
    near 0). It needs a true 3D shape (the detector's metric landmarks), not a flat one.
    """
    p = np.asarray(points_3d, dtype=np.float64)
    n = palm_cross(p)
    norm = np.linalg.norm(n)
    if norm < 1e-12:
        return 0.0
    n /= norm
    palm = p[[WRIST, INDEX_MCP, MIDDLE_MCP, PINKY_MCP]].mean(axis=0)
    size = np.linalg.norm(p[MIDDLE_MCP] - p[WRIST]) + 1e-9
    return float(((p[list(FINGER_JOINTS)] - palm) @ n).mean() / size)


def side_cue(uv: np.ndarray, width: int) -> float:
    """Egocentric prior in [-1, 1]: > 0 when the forearm comes from the right of the image.

    In first-person video the right arm enters from the right and the left from the left; the
    forearm runs from the wrist away from the middle knuckle.
    """
    wrist, mcp = uv[WRIST], uv[MIDDLE_MCP]
    d = wrist - mcp
    along = d[0] / (np.linalg.norm(d) + 1e-9)
    offset = (wrist[0] - width / 2) / (width / 2)
    return float(np.clip(0.5 * along + 0.5 * offset, -1.0, 1.0))


def finger_angle_deg(uv: np.ndarray) -> float:
    """Angle (degrees, 0 to 180) between the image's up and the hand's wrist -> middle-knuckle
    direction: 0 with the fingers up, 90 sideways, 180 hanging down.

    The camera wearer's arms enter a first-person image from below or the sides, so their
    fingers point up or sideways; a "hand" with its fingers pointing down is another person's
    (facing the wearer) or the detector's on an object.
    """
    d = np.asarray(uv, dtype=np.float64)[MIDDLE_MCP] - np.asarray(uv, dtype=np.float64)[WRIST]
    return float(np.degrees(np.arctan2(abs(d[0]), -d[1])))


def dorsal_cue(uv: np.ndarray) -> float:
    """Handedness in [-1, 1] from 2D keypoints if the back of the hand faces the camera: > 0 right.

    Seen from the back with the fingers up, a right hand has its thumb side (index knuckle) on
    the left and a left hand on the right; the sign of the 2D cross product of the
    wrist->middle-knuckle and pinky->index-knuckle directions says which, whatever the
    rotation in the image. A palm seen from the front gives the opposite sign, so this is only
    a tie-breaker: in first-person video the back of the working hand is what is seen most.
    """
    f = uv[MIDDLE_MCP] - uv[WRIST]
    lateral = uv[INDEX_MCP] - uv[PINKY_MCP]
    z = f[0] * lateral[1] - f[1] * lateral[0]
    return float(-z / (np.linalg.norm(f) * np.linalg.norm(lateral) + 1e-9))


# ----------------------------------------------------------------------------- tracking


@dataclass(frozen=True)
class ActorHandTrack(HandTrack):
    """A `HandTrack` that also carries the other hand's image keypoints, so the whole actor
    (both hands and forearms) can be masked while the robot replaces only the dominant hand.

    Attributes:
        other_keypoints_2d: (T, 21, 2) float32 pixels of the non-dominant hand (0 where absent).
        other_valid: (T,) bool, the non-dominant hand was found.
        other_not_wearer: (T,) bool, frames where that hand was judged not to be the wearer's
            (an object the detector took for a hand; the segment step's `not_wearer_frames`),
            or None: not judged.
        forearm, other_forearm: (T, 2) unit image directions from each hand's wrist along its
            forearm (NaN where that hand is not masked), judged over the whole clip by the
            segment step (`GrabCutMask.clip_forearms`), so that a clip cut into windows gets the
            directions the whole clip would; or None: judged by the mask backend itself.
    """

    other_keypoints_2d: np.ndarray | None = None
    other_valid: np.ndarray | None = None
    other_not_wearer: np.ndarray | None = None
    forearm: np.ndarray | None = None
    other_forearm: np.ndarray | None = None


@dataclass
class Detection:
    """One hand found in one frame (what a detector gives, after lifting)."""

    frame: int
    uv: np.ndarray  # (21, 2) pixels
    xyz: np.ndarray  # (21, 3) metres, camera frame
    score: float  # [0, 1]
    chirality: float
    side: float
    dorsal: float = 0.0
    world: np.ndarray | None = None  # (21, 3) the detector's metric hand shape, metres (for re-lifting)
    mirror: Detection | None = None  # the same hand found in the left-right mirrored frame, mirrored back


def mirrored_back(det: Detection, width: int) -> Detection:
    """A detection made in a frame mirrored left to right (`width` pixels wide, its K's cx
    mirrored too: W - 1 - cx), in the original frame: u -> W - 1 - u, the camera-frame x and the
    metric shape's x negated. A mirror turns a right hand into a left one, so the shape's
    `chirality` changes sign and the image cues are taken again."""
    uv = np.array(det.uv, dtype=np.float64, copy=True)
    uv[:, 0] = width - 1 - uv[:, 0]
    flip = np.array([-1.0, 1.0, 1.0])
    world = None if det.world is None else det.world * flip
    return Detection(det.frame, uv, det.xyz * flip, det.score, -det.chirality, side_cue(uv, width), dorsal_cue(uv), world)


@dataclass
class Track:
    """Detections of one hand over time."""

    detections: list[Detection] = field(default_factory=list)

    @property
    def last(self) -> Detection:
        return self.detections[-1]

    def handedness_score(self, side_weight: float = 1.0, dorsal_weight: float = 0.3, chirality_weight: float = 0.0) -> float:
        """> 0 right, < 0 left: the egocentric side prior, the back-of-hand cue as tie-breaker.

        The side prior (where the forearm enters the image) leads; when the hand is central
        with the forearm straight below, `dorsal_cue` decides. 3D chirality is off by default:
        MediaPipe's metric landmarks carry no information beyond its own label (on
        ../shared/data/images/wilor_ego_kitchen.jpg, the real video and synthetic clips the
        sign of `chirality(world landmarks)` agreed with the detector's label every time, and
        that label was wrong for the right hand in the photo and in the synthetic clips, and
        did not flip on the mirrored photo).
        """
        s = np.array([d.side for d in self.detections])
        score = side_weight * s.mean() + dorsal_weight * np.mean([d.dorsal for d in self.detections])
        if chirality_weight:
            score += chirality_weight * np.tanh(np.array([d.chirality for d in self.detections]) / 0.3).mean()
        return float(score)


def hand_size_px(uv: np.ndarray) -> float:
    """A hand's size in the image: the largest distance between its wrist and palm knuckles (pixels),
    which foreshortening shrinks along one direction only."""
    p = np.asarray(uv, dtype=np.float64)[[WRIST, *PALM_KNUCKLES]]
    return float(np.linalg.norm(p[:, None] - p[None], axis=-1).max())


def associate(per_frame: list[list[Detection]], width: int, *, max_jump: float = 0.25, max_gap: int = 5,
              max_size_ratio: float = 1.8, rate: float = 1.0) -> list[Track]:
    """Link detections into tracks by 2D position, greedily nearest first.

    Args:
        per_frame: detections of each frame.
        width: image width; a jump larger than `max_jump * width` (per frame of gap at 30 fps,
            capped at 3 such frames) starts a new track.
        max_gap: frames a track may miss before it ends.
        max_size_ratio: a detection more than this many times larger or smaller in the image
            (`hand_size_px`) than the track's last does not join it: a hand's distance does not
            change that much between neighbouring frames, while a detector's misfit (a small "hand"
            on an object next to the real one) can lie near it. Without this a misfit next to a
            track took its place and the real hand went on in another track (a 60 fps copy of
            ../shared/data/video/vitra_ego4d_spray_bottle.mp4, each frame twice: hands found in 56%
            of frames against 100% at 30 fps).
        rate: the clip's frame rate over 30 fps (a frame of gap at 60 fps allows half the jump).
    """
    tracks: list[Track] = []
    sizes = [[hand_size_px(d.uv) for d in dets] for dets in per_frame]
    last_size: dict[int, float] = {}
    for t, dets in enumerate(per_frame):
        live = [tr for tr in tracks if t - tr.last.frame <= max_gap + 1]
        pairs = []
        for i, d in enumerate(dets):
            for j, tr in enumerate(live):
                gap = t - tr.last.frame
                dist = np.linalg.norm(d.uv.mean(0) - tr.last.uv.mean(0))
                ratio = sizes[t][i] / max(last_size[id(tr)], 1e-6)
                if dist <= max_jump * width * min(gap / rate, 3) and 1.0 / max_size_ratio <= ratio <= max_size_ratio:
                    pairs.append((dist, i, j))
        used_d, used_t = set(), set()
        for _, i, j in sorted(pairs):
            if i in used_d or j in used_t:
                continue
            live[j].detections.append(dets[i])
            last_size[id(live[j])] = sizes[t][i]
            used_d.add(i)
            used_t.add(j)
        for i, d in enumerate(dets):
            if i not in used_d:
                tracks.append(Track([d]))
                last_size[id(tracks[-1])] = sizes[t][i]
    return tracks


def agree_chirality(det: Detection, hand: str, K: np.ndarray, *, refine_rotation: bool = True,
                    min_abs: float = 0.02) -> Detection:
    """The detection lifted with a metric shape of the hand it was labelled as.

    A detector that takes a right hand for a left one (MediaPipe does, on synthetic hands and
    some real ones) returns the mirror image of the hand in depth: the same 2D keypoints with
    the depth order reversed, so the palm normal points the wrong way (the 150-175 degree
    orientation flips). When the shape's `chirality` disagrees with `hand`, the detector may also
    have fitted the other hand's keypoints to the image: the thumb's where the little finger is,
    seen from the other side (MediaPipe on the seed-5 synthetic `cut` clip, every frame: its
    thumb lay nearer the true little finger than the true thumb in all 36). Then the detection of
    the same hand in the mirrored frame (`det.mirror`, see `MediaPipeHands`' `mirror_pass`) is
    taken where its shape is `hand`'s: the mirror turns the other hand's fit into this hand's,
    with the thumb where it is. Without such a mirror detection the depth axis is mirrored
    (MediaPipe's metric landmarks are roughly camera-aligned) and the hand is lifted again; the 2D
    keypoints stay.
    """
    want = 1.0 if hand == "right" else -1.0
    if det.chirality * want >= -min_abs:
        return det
    if det.mirror is not None and det.mirror.chirality * want > 0.0:
        return det.mirror
    mirrored = depth_mirrored(det, K, refine_rotation=refine_rotation)
    return det if mirrored is None else mirrored


def depth_mirrored(det: Detection, K: np.ndarray, *, refine_rotation: bool = True) -> Detection | None:
    """The detection lifted again with its metric shape mirrored in depth (the other hand's
    shape, same 2D keypoints), or None without a shape or where the lift fails."""
    if det.world is None:
        return None
    world = det.world * np.array([1.0, 1.0, -1.0])
    lift = lift_to_camera(det.uv, world, K, refine_rotation=refine_rotation)
    if not np.isfinite(lift.reprojection_px):
        return None
    return Detection(det.frame, det.uv, lift.keypoints_3d, det.score, -det.chirality, det.side, det.dorsal, world)


REFERENCE_FPS = 30.0
"""The frame rate the hands backend's frame counts and widths are given at (`smooth_sigma_frames`,
`fill_gap_frames`, `min_track_frames`, the depth smoothing, the tracker's gaps and the orientation
check's): `track_hands` scales them to the clip's rate, so a 60 fps clip is tracked over the same
times as a 30 fps one (before, a 60 fps copy of the spray clip, each frame twice, was smoothed over
half the time and its robot covered 0.55 of the arm against 0.81)."""


def frames_at(frames: float, rate: float) -> int:
    """`frames` at 30 fps as a whole number of frames at `rate` times that (at least 1)."""
    return max(1, int(np.floor(frames * rate + 0.5)))


def orientation_runs(R: np.ndarray, valid: np.ndarray, flip_deg: float = 75.0, max_gap: int = 3) -> list[np.ndarray]:
    """Runs of valid frames whose hand orientation changes by less than `flip_deg` frame to frame.

    Args:
        R: (T, 3, 3) hand rotations (any frame, the same for every t).
        valid: (T,) bool.
        flip_deg: a larger turn between neighbouring valid frames starts a new run (a hand turns
            a few degrees a frame; a detector's palm/back confusion turns it 120-180).
        max_gap: valid frames further apart than this start a new run too.

    Returns:
        Frame indices of each run, in time order.
    """
    idx = np.flatnonzero(valid)
    if not len(idx):
        return []
    runs, cur = [], [idx[0]]
    for a, b in zip(idx, idx[1:]):
        if b - a <= max_gap + 1 and _angle_deg(R[a], R[b]) < flip_deg:
            cur.append(b)
        else:
            runs.append(np.array(cur))
            cur = [b]
    runs.append(np.array(cur))
    return runs


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0))))


def consistent_orientation(R: np.ndarray, valid: np.ndarray, flip_deg: float = 75.0,
                           per_frame_deg: float = 12.0, max_flip_frames: int = 8, rate: float = 1.0) -> np.ndarray:
    """(T,) bool: the valid frames whose hand orientation agrees with the clip's main run.

    The longest run of `orientation_runs` is trusted; going outwards in time, a run is kept
    when its orientation next to the nearest kept frame is within `flip_deg` plus
    `per_frame_deg` per frame between them, so a run flipped by the detector (palm taken for
    the back of the hand, 120-180 degrees off) is dropped while a hand that really turns,
    slowly, across a short gap is kept. Runs longer than `max_flip_frames` are kept whatever
    their orientation: a detector's flips are brief, and a long run that disagrees is more
    likely a fast real turn the detector caught late (pouring).
    """
    valid = np.asarray(valid, dtype=bool)
    # the frame counts and the per-frame turn are at 30 fps; `rate` is the clip's rate over that
    per_frame_deg /= rate
    max_flip_frames = frames_at(max_flip_frames, rate)
    runs = orientation_runs(R, valid, flip_deg, max_gap=frames_at(3, rate))
    keep = np.zeros(len(valid), dtype=bool)
    if not runs:
        return keep
    ref = int(np.argmax([len(r) for r in runs]))
    keep[runs[ref]] = True
    last = runs[ref][-1]
    for run in runs[ref + 1:]:
        if len(run) > max_flip_frames or _angle_deg(R[last], R[run[0]]) < flip_deg + per_frame_deg * (run[0] - last - 1):
            keep[run] = True
            last = run[-1]
    first = runs[ref][0]
    for run in reversed(runs[:ref]):
        if len(run) > max_flip_frames or _angle_deg(R[first], R[run[-1]]) < flip_deg + per_frame_deg * (first - run[-1] - 1):
            keep[run] = True
            first = run[0]
    return keep


# ----------------------------------------------------------------------------- depth along a track


def depth_at_keypoints(depth_m: np.ndarray, uv: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(n, 21) float32 the depth map at each keypoint's pixel (nearest), NaN where the frame has
    no hand, the keypoint is outside the image or the depth there is not a positive finite value.

    Args:
        depth_m: (n, H, W) metres, the frames as seen (the hand included).
        uv: (n, 21, 2) keypoints, pixels (x, y).
        valid: (n,) bool.
    """
    depth_m = np.asarray(depth_m)
    n, H, W = depth_m.shape
    uv = np.asarray(uv, dtype=np.float64)
    out = np.full(uv.shape[:2], np.nan, np.float32)
    u, v = np.floor(uv[..., 0] + 0.5), np.floor(uv[..., 1] + 0.5)
    inside = np.asarray(valid, bool)[:, None] & np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    t, k = np.nonzero(inside)
    d = depth_m[t, v[t, k].astype(np.intp), u[t, k].astype(np.intp)].astype(np.float32)
    out[t, k] = np.where(np.isfinite(d) & (d > 0), d, np.nan)
    return out


HAND_DEPTH_POINTS = (WRIST, 1, *PALM_KNUCKLES)
"""The keypoints whose measured depth places the hand: the wrist, the thumb's base and the four
knuckles lie on the palm, where a detector's 2D keypoints are surest to fall on the hand (its
fingertips wander onto held objects and the background). On the five seed-5 synthetic clips run
with MediaPipe, matching these points' median depth put the palm within 6-33 mm of the truth
(cut 66 mm) against 47-343 mm from the hand's apparent size; all 21 points did worse (13-71 mm)."""


def _palm_depths(keypoints_3d: np.ndarray, valid: np.ndarray, measured: np.ndarray, surface_offset_m: float,
                 min_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: the fitted palm depth, the measured one (plus the skin offset; NaN where unknown)
    and whether both are there (`scale_to_measured_depth`)."""
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    pts = list(HAND_DEPTH_POINTS)
    m = np.asarray(measured, dtype=np.float64)[:, pts]
    fitted = np.median(kp[:, pts, 2], axis=1)
    ok = (np.isfinite(m).sum(axis=1) >= min_points) & np.asarray(valid, dtype=bool) & (fitted > 1e-3)
    target = np.full(len(kp), np.nan)
    if ok.any():
        target[ok] = np.nanmedian(m[ok], axis=1) + surface_offset_m
    ok &= np.nan_to_num(target, nan=0.0) > 1e-3
    return fitted, target, ok


def depth_ratio(keypoints_3d: np.ndarray, valid: np.ndarray, measured: np.ndarray, *, surface_offset_m: float = 0.008,
                min_points: int = 3) -> np.ndarray:
    """(T,) the measured palm depth over the fitted one per frame, unsmoothed (NaN where not measured).

    A detector's metric hand is an adult's, so a ratio far from 1 means its 2D keypoints do not
    span a hand at the measured distance: they cover part of it (on the synthetic cut clip, a fist
    round a knife seen from behind, MediaPipe's ratios were 0.48-0.65 and its orientations 68-178
    degrees off; on the clips it fits, 0.85-1.24 and 9-52 degrees).
    """
    fitted, target, ok = _palm_depths(keypoints_3d, valid, measured, surface_offset_m, min_points)
    return np.where(ok, target / np.where(ok, fitted, 1.0), np.nan)


def scale_to_measured_depth(keypoints_3d: np.ndarray, valid: np.ndarray, measured: np.ndarray, *,
                            surface_offset_m: float = 0.008, min_points: int = 3, sigma_frames: float = 3.0,
                            median_frames: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """The hand moved along its camera rays to the distance a depth map measures.

    The measured distance of a frame is the median depth of the palm points `HAND_DEPTH_POINTS`
    in the map plus `surface_offset_m` (the map sees the skin, the keypoints are joint centres:
    7-8 mm on the synthetic hand). It is smoothed along time in log depth within runs of
    measured frames: a running median (`running_median_centred`), then `smooth_linear_valid`,
    both of which keep a steady approach or retreat where it is at a run's ends; and each frame's
    keypoints are scaled about the camera centre (so they project where they did) to put the
    median of those points' fitted depths there. Frames with a hand but fewer than `min_points`
    measured palm points take the scale interpolated from their neighbours, so they keep the
    fitted motion; a clip with no measured frame is returned as it was.

    Args:
        keypoints_3d: (T, 21, 3) metres, camera frame.
        valid: (T,) bool.
        measured: (T, 21) the depth map at each keypoint (`depth_at_keypoints`), NaN where unknown.

    Returns:
        The scaled keypoints (T, 21, 3) and the per-frame scale (T,) (1 where unchanged).
    """
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    fitted, target, ok = _palm_depths(kp, valid, measured, surface_offset_m, min_points)
    scale = np.ones(len(kp))
    if not ok.any():
        return kp, scale
    log_t = running_median_centred(np.log(np.where(ok, target, 1.0)), ok, median_frames)
    target = np.exp(smooth_linear_valid(log_t, ok, sigma_frames))
    idx = np.flatnonzero(ok)
    log_s = np.log(target[idx] / fitted[idx])
    scale = np.where(valid, np.exp(np.interp(np.arange(len(kp)), idx, log_s)), 1.0)
    return kp * scale[:, None, None], scale


def smooth_hand_depth(z: np.ndarray, valid: np.ndarray, sigma_frames: float, median_frames: int = 5) -> np.ndarray:
    """Temporal smoothing of the hand's distance along a track, keeping its shape in depth.

    The hand's depth is the least certain part of a monocular lift (it comes from the apparent
    size of the hand, which the 2D keypoints' noise and the detector's shape changes make jump
    from frame to frame), while a hand moves a few centimetres a frame at most. The palm's
    depth (median of wrist and knuckles) is filtered in log space within each run of valid
    frames, first by a running median of `median_frames` (outliers) then by a Gaussian of
    `sigma_frames`; every keypoint's depth is scaled by the same per-frame factor.

    Args:
        z: (T, 21) keypoint depths, metres.
        valid: (T,) bool.
        sigma_frames: Gaussian width, frames (0: no Gaussian).
        median_frames: running-median window, frames (1 or less: none).

    Returns:
        (T, 21) depths.
    """
    z = np.asarray(z, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    palm = np.median(z[:, [WRIST, *PALM_KNUCKLES]], axis=1)
    ok = valid & np.isfinite(palm) & (palm > 1e-3)
    if not ok.any():
        return z
    log_z = np.log(np.where(ok, palm, 1.0))
    out = log_z.copy()
    half = max(0, int(median_frames) // 2)
    if half:
        run = np.cumsum(~ok)
        for t in np.flatnonzero(ok):
            lo, hi = max(0, t - half), min(len(ok), t + half + 1)
            sel = np.arange(lo, hi)
            sel = sel[ok[sel] & (run[sel] == run[t])]
            out[t] = np.median(log_z[sel])
    if sigma_frames > 0:
        out = smooth_valid(out, ok, sigma_frames)
    factor = np.where(ok, np.exp(out - log_z), 1.0)
    return z * factor[:, None]


def smooth_valid(x: np.ndarray, valid: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along time (axis 0) that averages only valid frames of the same run."""
    T = len(x)
    radius = max(1, int(round(3 * sigma)))
    offsets = np.arange(-radius, radius + 1)
    weights = np.exp(-0.5 * (offsets / sigma) ** 2)
    run = np.cumsum(~valid)  # frames of one valid run share a value
    out = x.copy()
    for t in np.flatnonzero(valid):
        acc = np.zeros_like(x[t])
        total = 0.0
        for o, w in zip(offsets, weights):
            s = t + o
            if 0 <= s < T and valid[s] and run[s] == run[t]:
                acc += w * x[s]
                total += w
        out[t] = acc / total
    return out


def running_median_centred(x: np.ndarray, valid: np.ndarray, frames: int) -> np.ndarray:
    """(T,) running median of `frames` (odd) along time over valid frames of the same run, its
    window shrunk symmetrically near a run's ends (a window cut on one side is the median of a
    trend's neighbours on the other, half a window off)."""
    x = np.asarray(x, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    out = x.copy()
    half = max(0, int(frames) // 2)
    if not half:
        return out
    idx = np.flatnonzero(valid)
    starts = idx[np.r_[True, np.diff(idx) > 1]]
    ends = idx[np.r_[np.diff(idx) > 1, True]]
    for a, b in zip(starts, ends):
        for t in range(a, b + 1):
            h = min(half, t - a, b - t)
            out[t] = np.median(x[t - h:t + h + 1])
    return out


def smooth_linear_valid(x: np.ndarray, valid: np.ndarray, sigma: float) -> np.ndarray:
    """(T,) Gaussian-weighted local linear fit along time, over valid frames of the same run.

    Inside a run it is the Gaussian mean of `smooth_valid`; at a run's ends, where the window is
    one-sided, the line through the neighbours is evaluated at the frame instead of their mean,
    so a steady approach or retreat is not pulled towards the run's middle (a Gaussian mean of
    sigma 3 at the first frame of a hand approaching 5 mm a frame is 14 mm off).
    """
    x = np.asarray(x, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if sigma <= 0:
        return x.copy()
    T = len(x)
    radius = max(1, int(round(3 * sigma)))
    run = np.cumsum(~valid)
    out = x.copy()
    for t in np.flatnonzero(valid):
        s = np.arange(max(0, t - radius), min(T, t + radius + 1))
        s = s[valid[s] & (run[s] == run[t])]
        w = np.exp(-0.5 * ((s - t) / sigma) ** 2)
        d = (s - t).astype(np.float64)
        sw, swd, swdd = w.sum(), (w * d).sum(), (w * d * d).sum()
        den = sw * swdd - swd * swd
        if len(s) < 3 or den <= 1e-9 * sw * sw:
            out[t] = (w * x[s]).sum() / sw
            continue
        # the fitted line a + b d at d = 0: a = (swdd * swx - swd * swdx) / den
        swx, swdx = (w * x[s]).sum(), (w * d * x[s]).sum()
        out[t] = (swdd * swx - swd * swdx) / den
    return out


# ----------------------------------------------------------------------------- the palm's tilt


PALM_TILT_POINTS = (WRIST, *PALM_KNUCKLES)
"""The keypoints whose measured depths tilt the hand (`tilt_to_measured_depth`): the wrist and the
four knuckles. The thumb's base is left out: it lies inside the thenar eminence, deeper beneath
the skin than the others (15 mm on the synthetic hand against 6-8), by an amount that depends on
which side of the hand is seen."""

PALM_WIDTH_RATIO = (0.5, 0.8)
"""The range of a hand's palm width (index to little-finger knuckle) over its length (wrist to the
knuckles, their mean), between the joint centres: about 0.6-0.7 on adult hands (0.62 on the
synthetic one). A tilt is taken only if it leaves the palm no farther outside this range than it
was: measured depths of points that are not on the palm (a detection's keypoints on a held
object or the background) squash it."""


def palm_width_ratio(keypoints_3d: np.ndarray) -> np.ndarray:
    """(...,) palm width over palm length of (..., 21, 3) keypoints (`PALM_WIDTH_RATIO`)."""
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    length = np.linalg.norm(kp[..., PALM_KNUCKLES, :] - kp[..., WRIST:WRIST + 1, :], axis=-1).mean(axis=-1)
    width = np.linalg.norm(kp[..., INDEX_MCP, :] - kp[..., PINKY_MCP, :], axis=-1)
    return width / np.maximum(length, 1e-9)


def _outside_palm_range(ratio: float) -> float:
    """How far (in log) a palm's width ratio lies outside `PALM_WIDTH_RATIO`: 0 inside."""
    if ratio <= 0:
        return np.inf
    lo, hi = PALM_WIDTH_RATIO
    return max(0.0, float(np.log(lo / ratio)), float(np.log(ratio / hi)))


MAX_TILT_TURN_DEG = 40.0
"""The most a tilt may turn the palm's normal. Over 20 synthetic clips (MediaPipe's tracks, the true
depth map), tilts that turned the hand by up to 40 degrees brought it nearer the truth (frames
within 20 degrees of their turn: median error 13 -> 7.5 degrees; 20-40: 34 -> 14); larger ones
mostly turned detections that were already flipped palm for back further away (40-60: 9 better,
22 worse; over 90: 1 better, 28 worse)."""


def palm_normal(keypoints_3d: np.ndarray) -> np.ndarray:
    """(..., 3) unit normal of the palm, (index knuckle - wrist) x (little-finger knuckle - wrist)."""
    n = palm_cross(keypoints_3d)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


def palm_tilts(keypoints_3d: np.ndarray, valid: np.ndarray, measured: np.ndarray, K: np.ndarray, *,
               surface_offset_m: float = 0.008, min_points: int = 4, near_m: float = 0.08,
               max_residual_m: float = 0.008) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's hand turned so its palm lies as the depth map measures it, and how far that
    turns the palm's normal: the tilt of `tilt_to_measured_depth` before it is judged.

    Returns:
        The tilted keypoints (T, 21, 3), NaN where a frame has no tilt (not valid, fewer than
        `min_points` palm points measured near the palm, or a point behind the camera), and the
        turn of the palm's normal (T,) degrees, NaN there too.
    """
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    out = np.full_like(kp, np.nan)
    turn = np.full(len(kp), np.nan)
    K = np.asarray(K, dtype=np.float64)
    pts = np.asarray(PALM_TILT_POINTS)
    meas = np.asarray(measured, dtype=np.float64)
    for t in np.flatnonzero(np.asarray(valid, dtype=bool)):
        z = kp[t, :, 2]
        if (z <= 1e-3).any():
            continue
        m = meas[t, pts] + surface_offset_m
        ok = np.isfinite(m)
        if ok.sum() < min_points:
            continue
        ok &= np.abs(np.where(ok, m, np.inf) - np.median(m[ok])) <= near_m
        if ok.sum() < min_points:
            continue
        r = np.where(ok, m, 0.0) - z[pts]
        while True:
            xy = kp[t, pts[ok], :2]
            A = np.c_[np.ones(ok.sum()), xy - xy.mean(axis=0)]
            coef = np.linalg.lstsq(A, r[ok], rcond=None)[0]
            err = np.abs(r[ok] - A @ coef)
            if err.max() <= max_residual_m or ok.sum() <= min_points:
                break
            ok[np.flatnonzero(ok)[int(np.argmax(err))]] = False
        dz = (kp[t, :, :2] - xy.mean(axis=0)) @ coef[1:]
        new = backproject(project(kp[t], K), z + dz, K)
        if (new[:, 2] <= 1e-3).any():
            continue
        out[t] = new
        turn[t] = np.degrees(np.arccos(np.clip(palm_normal(new) @ palm_normal(kp[t]), -1.0, 1.0)))
    return out, turn


def tilt_to_measured_depth(keypoints_3d: np.ndarray, valid: np.ndarray, measured: np.ndarray, K: np.ndarray, *,
                           surface_offset_m: float = 0.008, min_points: int = 4, near_m: float = 0.08,
                           max_residual_m: float = 0.008, max_turn_deg: float = MAX_TILT_TURN_DEG,
                           tilts: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The hand turned so its palm lies as the depth map measures it, each keypoint on its ray.

    A monocular detector's depths within the hand are its weakest part: on the seed-5 synthetic
    clips MediaPipe's palm was tilted 17-49 degrees off the truth, frame after frame, while a
    depth map of the frames as seen had each palm point within a few millimetres. Per frame, the
    differences between the measured depths of the palm points `PALM_TILT_POINTS` (plus
    `surface_offset_m`) and the fitted ones are fitted by a plane over the points' lateral
    position, centred on them (so the palm's distance, which `scale_to_measured_depth` set and
    smoothed, stays), and every keypoint's depth is corrected by that plane, its 2D position
    kept. Points whose measured depth is more than `near_m` from the palm's median are off the
    hand; the worst-fitting point is dropped while one is more than `max_residual_m` off the
    plane (a knuckle hidden behind a finger), down to `min_points`. The wrist is the one point
    along the palm's length away from the knuckles' row, so its depth sets that tilt and cannot
    be told wrong by the others: a wrist hidden behind a sleeve nearer the camera tilts the palm.
    A frame with fewer points, whose tilt would turn the palm's normal by more than
    `max_turn_deg` (`MAX_TILT_TURN_DEG`: a detection with palm and back flipped is not mended
    by a tilt, only turned further), or whose tilted palm has proportions further from a hand's
    (`PALM_WIDTH_RATIO`) than before, is left as it was.

    Args:
        keypoints_3d: (T, 21, 3) metres, camera frame (in front of the camera).
        valid: (T,) bool.
        measured: (T, 21) the depth map at each keypoint, metres, NaN where unknown.
        K: (3, 3) intrinsics.
        tilts: these keypoints' `palm_tilts` with the same options, if made already (on these or
            more valid frames: only `valid` ones are tilted).

    Returns:
        The keypoints (T, 21, 3) and which frames were tilted (T,) bool.
    """
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    out = kp.copy()
    tilted = np.zeros(len(kp), dtype=bool)
    new, turn = tilts if tilts is not None else palm_tilts(kp, valid, measured, K, surface_offset_m=surface_offset_m,
                                                           min_points=min_points, near_m=near_m, max_residual_m=max_residual_m)
    for t in np.flatnonzero(np.asarray(valid, dtype=bool) & np.isfinite(turn) & (turn <= max_turn_deg)):
        if _outside_palm_range(float(palm_width_ratio(new[t]))) > _outside_palm_range(float(palm_width_ratio(kp[t]))):
            continue
        out[t], tilted[t] = new[t], True
    return out, tilted
