"""The embedded CPU body mask: GrabCut seeded by the hand keypoints, kept consistent over time.

The whole actor is masked: the dominant hand and, where the hands backend found it, the other
hand, each with its forearm (`split_masks` also returns the dominant arm's part alone, which
the robot replaces).

Seeds per frame, from the 21 keypoints (scaled by the hand's size in pixels):
- sure foreground: the skeleton's bones drawn thick, and the first part of the forearm axis;
- probable foreground: the keypoints' convex hull dilated, and a forearm band running from the
  wrist to the image border (the sleeve is part of the actor). Its direction is searched in a
  fan between the hand's axis and the shoulder of the hand's side, each direction scored by
  how uniform the image is along it and how different beside it; the near-best directions of a
  frame are its ties, and along a track's run of frames the path through the ties that turns
  least, while keeping near the priors, wins (`forearm_directions`), so a frame where the sleeve has the colour of what lies
  beside it keeps its neighbours' direction;
- probable background: a ring around those; sure background: everything farther.
GrabCut then grows the mask over the skin and sleeve colours. Over time, each frame's mask
is voted with its two neighbours' masks shifted by the hand's 2D motion (a majority of three),
which removes one-frame flicker and one-frame holes. Frames with no hand get an empty mask.

Then a hand detector (MediaPipe's landmarker, frame by frame, `detector`) looks for what the
tracks missed, since the criterion is that no hand a detector finds survives the inpainting:
- every hand it finds in the source frame, or in parts of its lower half where a small hand is
  larger for it (`detect_tiles`; score >= `detect_score`), whose keypoints are not
  mostly inside the mask already (a hand the tracker dropped, the other hand at the border)
  is masked the same way, from its own keypoints;
- `recheck` times, the masked region is filled (OpenCV's fast inpainting at half size, a
  stand-in for the inpaint step) and the detector runs again; where it still finds a hand that
  touches the mask (fingers left around a held object, the back of the hand) the mask grows by that
  detection's mask and its keypoint hull with a margin (`recheck_grow`). The hull may take a
  little of a held object with it.

Last, bare arms entering the image at its border that neither the tracks nor the detector found
are masked by the clip's own skin colour, learnt on the tracked hands (`skin_arms`,
`segmentation.skin`).

The wearer's arms enter a first-person image at its border (`wearer_at_border`): an other-hand
track whose mask reaches the border in fewer than `WEARER_BORDER_SHARE` of its frames (each run
of frames judged on `WEARER_SAMPLES` of them) is not the wearer's hand but the detector's on an
object (the spray clip's red cloth, tracked over 14 frames, reached it in one, through GrabCut
leaking over the table), so it is not masked, nor are detections on it. A tracked hand whose
forearm GrabCut loses in some frames (the kitchen clip's left forearm against the floor of its
colour) stays masked: its track reaches the border in most frames. Single detections are not
judged so: where GrabCut keeps the hand but not its sleeve (the synthetic actor's, in some
frames), a real hand would be left.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from embodiswap.models.hands.lifting import finger_angle_deg
from embodiswap.models.protocols import ClipFrames, HandTrack
from embodiswap.models.segmentation import skin as skin_colour
from embodiswap.models.threads import resolve_workers, thread_map
from embodiswap.robots.geometry import INDEX_MCP, MIDDLE_MCP, PINKY_MCP, WRIST

log = logging.getLogger(__name__)

WEARER_BORDER_SHARE = 0.5
"""With `wearer_at_border`, an other-hand track is the wearer's when its mask reaches the image
border in at least this share of its frames."""
WEARER_SAMPLES = 8
"""Frames of each run of an other-hand track looked at to judge it (spread over the run)."""
BORDER_MARGIN = 0.01
"""A mask reaches the border when it comes within this share of the image width of it (at least 3 px)."""

OTHER_SIDE = {"left": "right", "right": "left"}
"""The other hand's side, by the dominant hand's."""

GRABCUT_SEED = 0x2545F491
"""Seed of OpenCV's generator before each frame's GrabCut (its GMMs start from k-means++)."""


class GrabCutMask:
    """Hand and forearm mask by GrabCut from keypoint seeds.

    Args:
        iterations: GrabCut iterations per frame.
        work_px: the region around the hand is resized so its longer side is at most this many
            pixels before GrabCut (cost grows with area; the mask is upsampled back).
        bone_width: sure-foreground bone thickness, as a fraction of the hand size (wrist to
            middle knuckle in pixels).
        hull_dilate: probable-foreground growth of the keypoint hull, fraction of hand size.
        forearm: add the forearm band (set False for gloves or cropped hands).
        forearm_width: forearm band width as a fraction of the palm width (index to pinky
            knuckle); wider than the palm because a sleeve is.
        background_margin: ring of probable background beyond the probable foreground, fraction
            of hand size; beyond it is sure background.
        temporal: vote each frame's mask with its neighbours' (motion-compensated).
        forearm_sure: length of the forearm's axis marked sure foreground, in hand sizes, so
            the sleeve's colour is in GrabCut's foreground model (it differs from the skin).
        forearm_widening: the band's half-width grows by this fraction per hand size along it.
        forearm_prior: "shoulder": the forearm runs from the wrist to the shoulder of the
            hand's side, below the image (first-person video); "axis": it continues the hand's
            axis (a straight wrist; third-person views).
        shoulder_xy: the right shoulder's position as fractions of (width, height) of the
            image; the left one is mirrored.
        hull_sure: the keypoints' convex hull, grown by this fraction of the hand size, is sure
            foreground (0: only the bones are), so fingers wrapped round an object stay in.
        detector: "mediapipe" (the hand landmarker on each frame, see the module docstring; skipped
            with a warning when its model bundle is not built) or None (the tracks only).
        detect_score: a detection counts as a hand from this score (the hands backend's
            detection threshold).
        detect_covered: a detected hand with at least this fraction of its keypoints inside
            the mask is already masked.
        recheck: detector passes on the filled frame (0 = none).
        recheck_grow: margin of a re-found hand's keypoint hull, fraction of its hand size.
        detect_tiles: the first pass also looks at parts of the lower image, where the detector
            finds hands too small for it in the whole frame: (width fraction, top as a fraction
            of the height, count) per row of tiles spread across the width. The default: two
            tiles 60% wide below 35%, three 40% wide below 50% (they found both hands of the GIF
            clip in most frames, the whole frame in none), and the hands backend's own lower
            row (`CROP_TILES`: three half-width tiles below 40%), so this pass looks wherever
            the backend's crop pass finds a small hand (the quality step's hands-left check
            runs that backend on the composites). With that row, valid composite frames where
            the backend finds a hand where the actor was (keypoints on the actor mask grown 15 px):
            kitchen 13 -> 5 %, Ego4D spray 32 -> 28 %, GIF 38 -> 25 %. () turns it off.
        skin_arms: first-person video: bare arms entering the image at its border that no hand
            detector found are masked by the clip's own skin colour, learnt on the tracked hands
            (`segmentation.skin`; the Ego4D GIF clip's sponge hand, never found by MediaPipe in
            most frames). False: only what the tracks and the detector found.
        workers: threads the frames' GrabCut and the detector's landmarkers run on (default
            `models.threads.default_workers()`: EMBODISWAP_CPU_WORKERS, else 2; 1: the calling
            thread). The masks do not depend on it: GrabCut's random start is seeded on each
            frame (`GRABCUT_SEED`).
        max_finger_angle_deg: the first pass skips detections whose fingers hang down further
            than this from the image's up (`lifting.finger_angle_deg`; the hands backend's
            `max_finger_angle_deg`): they are not the wearer's hands but another person's or the
            detector's on an object (the GIF clip's blender was masked, inpainted and its blob
            found again as a hand left). 180 masks every detection.
        wearer_at_border: first-person video: the wearer's arms enter the image at its border,
            so an other-hand track whose mask seldom reaches it is not masked, nor are the
            detections on it (module docstring). False masks them (third-person views, where
            arms need not reach the border).
    """

    CHEAP_TO_BUILD = True
    """Its constructor loads nothing: `check_backend_options` builds it to check given options early."""

    def __init__(
        self,
        iterations: int = 3,
        work_px: int = 256,
        bone_width: float = 0.16,
        hull_dilate: float = 0.25,
        forearm: bool = True,
        forearm_width: float = 1.4,
        background_margin: float = 0.6,
        temporal: bool = True,
        forearm_sure: float = 3.0,
        forearm_widening: float = 0.25,
        forearm_prior: str = "shoulder",
        shoulder_xy: tuple[float, float] = (1.0, 1.1),
        hull_sure: float = 0.0,
        detector: str | None = "mediapipe",
        detect_score: float = 0.2,
        detect_covered: float = 0.6,
        recheck: int = 1,
        recheck_grow: float = 0.35,
        detect_tiles: tuple[tuple[float, float, int], ...] = ((0.6, 0.35, 2), (0.4, 0.5, 3), (0.5, 0.4, 3)),
        max_finger_angle_deg: float = 120.0,
        wearer_at_border: bool = True,
        skin_arms: bool = True,
        workers: int | None = None,
    ) -> None:
        self.workers = resolve_workers(workers)
        if detector not in ("mediapipe", None):
            raise ValueError(f"detector must be 'mediapipe' or None, not {detector!r}")
        if not 0.0 < float(max_finger_angle_deg) <= 180.0:
            raise ValueError(f"max_finger_angle_deg must be in (0, 180] degrees (180 masks every detection), not {max_finger_angle_deg!r}")
        self.hull_sure = hull_sure
        self.detector = detector
        self.detect_score = detect_score
        self.detect_covered = detect_covered
        self.recheck = recheck
        self.recheck_grow = recheck_grow
        self.detect_tiles = tuple(tuple(x) for x in (detect_tiles or ()))
        self.max_finger_angle_deg = float(max_finger_angle_deg)
        self.wearer_at_border = bool(wearer_at_border)
        self.skin_arms = bool(skin_arms)
        self.skin_model: skin_colour.SkinModel | None = None
        """The clip's skin colour (`learn_skin`), learnt once by the caller over the whole clip; else per call."""
        self.skin_grown = np.zeros(0, bool)
        """Per frame of the last `split_masks` call: whether `wearer_arms` grew its mask."""
        self._warned = False
        self.iterations = iterations
        self.work_px = work_px
        self.bone_width = bone_width
        self.hull_dilate = hull_dilate
        self.forearm = forearm
        self.forearm_width = forearm_width
        self.background_margin = background_margin
        self.temporal = temporal
        if forearm_prior not in ("shoulder", "axis", "between"):
            raise ValueError(f"forearm_prior must be 'shoulder', 'axis' or 'between', not {forearm_prior!r}")
        self.forearm_prior = forearm_prior
        self.forearm_sure = forearm_sure
        self.forearm_widening = forearm_widening
        self.shoulder_xy = tuple(shoulder_xy)

    def forearm_direction(self, uv: np.ndarray, height: int, width: int, hand: str | None, rgb: np.ndarray | None = None) -> np.ndarray:
        """Unit 2D direction from the wrist along the forearm (one frame; `forearm_directions`
        chooses a track's directions together). See `forearm_fan`."""
        fan = self.forearm_fan(uv, height, width, hand, rgb)
        if not isinstance(fan, tuple):
            return fan
        angles, scores, a_prior = fan
        a = angles[_fan_path([(angles, scores, a_prior)])[0]]
        return np.array([np.cos(a), np.sin(a)])

    def forearm_directions(self, clip: ClipFrames, uv: np.ndarray, valid: np.ndarray, hand: str | None) -> np.ndarray:
        """(T, 2) unit forearm directions of a hand track (keypoints (T, 21, 2), valid (T,)), NaN
        where not valid. Each frame's fan is scored as `forearm_fan` does; within a run of
        consecutive valid frames the near-best directions of each frame are its ties, and the
        path through them that turns least from frame to frame, while keeping near the priors
        (`PRIOR_WEIGHT`), wins: a sleeve the colour of the floor in some frames keeps the direction it had in
        the frames where it showed, instead of jumping to an edge of the fan."""
        valid = np.asarray(valid, dtype=bool)
        uv = np.asarray(uv, dtype=np.float64)
        T, (W, H) = len(valid), clip.size
        out = np.full((T, 2), np.nan)
        todo = np.flatnonzero(valid)
        fans = dict(zip(todo.tolist(), thread_map(lambda t: self.forearm_fan(uv[t], H, W, hand, clip.rgb[t]), todo, self.workers)))
        edges = np.diff(np.r_[0, valid.astype(np.int8), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            run = [fans[t] for t in range(a, b)]
            if not isinstance(run[0], tuple):  # no side given (the same for the whole track): each frame's axis
                out[a:b] = np.stack(run)
                continue
            ang = np.array([fan[0][k] for fan, k in zip(run, _fan_path(run))])
            out[a:b] = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        return out

    def forearm_fan(self, uv: np.ndarray, height: int, width: int, hand: str | None, rgb: np.ndarray | None = None):
        """The scored directions from the wrist along the forearm: (angles (13,) radians, scores
        (13,), the prior's angle); without an image or a side, the direction itself (2,).

        Two priors bound it: the hand's own axis continued (middle knuckle -> wrist; right for
        a straight wrist) and, in first-person video, the direction to the shoulder of the
        hand's side below the image (`shoulder_xy`; right for a bent wrist). With an image,
        directions in the fan between them (and 20 degrees beyond) are scored by how uniform
        the image is along each (a sleeve or bare skin) times how different it is beside it;
        the prior (`forearm_prior`) breaks ties, which is what happens when the sleeve has the
        colour of the table. (Scoring by likeness to the pixels just beyond the wrist, and a
        fan of +-90 degrees, were measured worse on the synthetic clips.)
        """
        axis = uv[WRIST] - uv[MIDDLE_MCP]
        axis = axis / (np.linalg.norm(axis) + 1e-9)
        if hand not in ("left", "right"):
            return axis if np.isfinite(axis).all() and axis.any() else np.array([0.0, 1.0])
        fx, fy = self.shoulder_xy
        to_shoulder = np.array([width * (fx if hand == "right" else 1.0 - fx), height * fy]) - uv[WRIST]
        to_shoulder /= np.linalg.norm(to_shoulder) + 1e-9
        prior = {"shoulder": to_shoulder, "axis": axis, "between": axis + to_shoulder}[self.forearm_prior]
        prior = prior / (np.linalg.norm(prior) + 1e-9)
        if rgb is None:
            return prior
        a0, a1 = np.arctan2(axis[1], axis[0]), np.arctan2(to_shoulder[1], to_shoulder[0])
        span = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
        angles = a0 + np.linspace(min(0.0, span) - 0.35, max(0.0, span) + 0.35, 13)
        hand_px = hand_size(uv)
        palm_px = max(float(np.linalg.norm(uv[INDEX_MCP] - uv[PINKY_MCP])), 0.5 * hand_px)
        img = cv2.blur(rgb, (3, 3)).astype(np.float32)
        H, W = img.shape[:2]

        def colours(points: np.ndarray) -> np.ndarray:
            ok = (points[:, 0] >= 0) & (points[:, 0] < W) & (points[:, 1] >= 0) & (points[:, 1] < H)
            p = points[ok].astype(int)
            return img[p[:, 1], p[:, 0]]

        scores = []
        along = np.linspace(0.8, 3.0, 10) * hand_px
        for a in angles:
            d = np.array([np.cos(a), np.sin(a)])
            n = np.array([-d[1], d[0]])
            c = colours(np.concatenate([uv[WRIST] + along[:, None] * d + k * 0.25 * palm_px * n for k in (-1, 0, 1)]))
            if len(c) < 6:
                scores.append(0.0)
                continue
            # a forearm is one colour along its axis (skin or sleeve) and unlike what lies beside it
            median = np.median(c, axis=0)
            coherent = np.mean(np.linalg.norm(c - median, axis=1) < 30.0)
            beside = np.concatenate([colours(uv[WRIST] + along[:, None] * d + k * 1.3 * palm_px * n) for k in (-1, 1)])
            contrast = np.mean(np.linalg.norm(beside - median, axis=1) >= 30.0) if len(beside) else 0.0
            scores.append(coherent * contrast)
        return angles, np.array(scores), float(np.arctan2(prior[1], prior[0]))

    def seeds(self, uv: np.ndarray, height: int, width: int, forearm_dir: np.ndarray | None = None) -> np.ndarray:
        """(H, W) uint8 GrabCut labels (cv2.GC_*) for one frame's keypoints (21, 2) pixels.

        `forearm_dir` is the unit direction of the forearm from the wrist (default: the hand's
        axis continued, middle knuckle -> wrist).
        """
        hand_px = hand_size(uv)
        palm_px = max(float(np.linalg.norm(uv[INDEX_MCP] - uv[PINKY_MCP])), 0.5 * hand_px)
        sure = np.zeros((height, width), np.uint8)
        probable = hull_mask(uv, height, width, max(1, int(round(self.hull_dilate * hand_px))))
        bone = max(1, int(round(self.bone_width * hand_px)))
        if self.hull_sure > 0:
            sure = hull_mask(uv, height, width, self.hull_sure * hand_px)
        sure[skin_colour.bone_mask(uv, height, width, bone)] = 1
        if self.forearm:
            d = uv[WRIST] - uv[MIDDLE_MCP] if forearm_dir is None else np.asarray(forearm_dir, dtype=np.float64)
            d = d / (np.linalg.norm(d) + 1e-9)
            length = 1.5 * (width + height)  # well past the border
            n = np.array([-d[1], d[0]])
            # the forearm comes nearer the camera towards the border, so it widens (perspective)
            w0 = 0.5 * self.forearm_width * palm_px
            w1 = w0 * (1.0 + self.forearm_widening * length / hand_px)
            far = uv[WRIST] + d * length
            band = np.array([uv[WRIST] + w0 * n, far + w1 * n, far - w1 * n, uv[WRIST] - w0 * n])
            cv2.fillConvexPoly(probable, np.round(np.clip(band, -1e5, 1e5)).astype(np.int32), 1)
            near = uv[WRIST] + d * self.forearm_sure * hand_px
            cv2.line(sure, tuple(map(int, uv[WRIST])), tuple(map(int, near)), 1, max(1, bone))
        ring = max(2, int(round(self.background_margin * hand_px)))
        maybe_bg = cv2.dilate(probable, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ring + 1,) * 2))
        labels = np.full((height, width), cv2.GC_BGD, np.uint8)
        labels[maybe_bg > 0] = cv2.GC_PR_BGD
        labels[probable > 0] = cv2.GC_PR_FGD
        labels[sure > 0] = cv2.GC_FGD
        return labels

    def frame_mask(self, rgb: np.ndarray, uv: np.ndarray, hand: str | None = None, direction: np.ndarray | None = None) -> np.ndarray:
        """(H, W) bool mask of one frame from its keypoints (21, 2) pixels; `hand` left/right;
        `direction` the forearm's (default: this frame's `forearm_direction`)."""
        H, W = rgb.shape[:2]
        if self.forearm and direction is None:
            direction = self.forearm_direction(uv, H, W, hand, rgb)
        labels = self.seeds(uv, H, W, direction)
        ys, xs = np.nonzero(labels != cv2.GC_BGD)
        if len(xs) == 0:
            return np.zeros((H, W), bool)
        x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        crop_rgb, crop_lab = rgb[y0:y1, x0:x1], labels[y0:y1, x0:x1]
        ch, cw = crop_lab.shape
        scale = min(1.0, self.work_px / max(ch, cw))
        if scale < 1.0:
            size = (max(1, round(cw * scale)), max(1, round(ch * scale)))
            crop_rgb = cv2.resize(crop_rgb, size, interpolation=cv2.INTER_AREA)
            crop_lab = cv2.resize(crop_lab, size, interpolation=cv2.INTER_NEAREST)
        fg = np.isin(crop_lab, (cv2.GC_FGD, cv2.GC_PR_FGD))
        bg = np.isin(crop_lab, (cv2.GC_BGD, cv2.GC_PR_BGD))
        if fg.any() and bg.any():
            bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
            work = crop_lab.copy()
            # GrabCut's k-means start draws from OpenCV's per-thread generator: seeded here, a
            # frame's mask depends on the frame alone, not on what ran before it in its thread
            cv2.setRNGSeed(GRABCUT_SEED)
            cv2.grabCut(np.ascontiguousarray(crop_rgb[:, :, ::-1]), work, None, bgd, fgd, self.iterations, cv2.GC_INIT_WITH_MASK)
            crop_mask = np.isin(work, (cv2.GC_FGD, cv2.GC_PR_FGD)).astype(np.uint8)
        else:
            crop_mask = fg.astype(np.uint8)
        crop_mask = keep_seeded(crop_mask, crop_lab == cv2.GC_FGD)
        if scale < 1.0:
            crop_mask = cv2.resize(crop_mask, (cw, ch), interpolation=cv2.INTER_LINEAR)
        out = np.zeros((H, W), bool)
        out[y0:y1, x0:x1] = crop_mask > 0
        return out

    def hand_masks(self, clip: ClipFrames, uv: np.ndarray, valid: np.ndarray, hand: str | None,
                   directions: np.ndarray | None = None) -> np.ndarray:
        """(T, H, W) bool masks of one hand and its forearm from its keypoints (T, 21, 2), the
        forearm along `directions` (T, 2) (default: the track's `forearm_directions`)."""
        T, (W, H) = clip.num_frames, clip.size
        valid = np.asarray(valid, dtype=bool)
        uv = np.asarray(uv, dtype=np.float64)
        masks = np.zeros((T, H, W), bool)
        todo = np.flatnonzero(valid)
        if not self.forearm:
            directions = [None] * T
        elif directions is None:
            directions = self.forearm_directions(clip, uv, valid, hand)
        for t, m in zip(todo, thread_map(lambda t: self.frame_mask(clip.rgb[t], uv[t], hand, directions[t]), todo, self.workers)):
            masks[t] = m
        if self.temporal and T > 1:
            masks = temporal_vote(masks, uv, valid)
        return masks

    def split_masks(self, clip: ClipFrames, hands: HandTrack) -> tuple[np.ndarray, np.ndarray]:
        """The whole actor's mask (both hands and forearms) and the dominant arm's part of it.

        The other hand comes from `hands.other_keypoints_2d` where the hands backend found it
        (`ActorHandTrack`); it is masked the same way, with the opposite side's forearm prior,
        unless `wearer_at_border` finds it is not the wearer's (module docstring).
        """
        given = getattr(hands, "forearm", None) is not None
        dom_dirs = (None if not self.forearm else hands.forearm if given
                    else self.forearm_directions(clip, hands.keypoints_2d, hands.valid, hands.hand))
        dominant = self.hand_masks(clip, hands.keypoints_2d, hands.valid, hands.hand, dom_dirs)
        other_uv, other_valid = getattr(hands, "other_keypoints_2d", None), getattr(hands, "other_valid", None)
        other_hand = OTHER_SIDE.get(hands.hand)
        not_actor = None
        if other_uv is not None and other_valid is not None and np.any(other_valid):
            not_wearer = getattr(hands, "other_not_wearer", None)
            if not_wearer is None:  # not judged over the whole clip by the caller: judged here
                not_wearer = self.other_not_wearer(clip, hands)
            not_wearer = np.asarray(not_wearer, dtype=bool) & np.asarray(other_valid, dtype=bool)
            if not_wearer.any():
                H, W = dominant.shape[1:]
                not_actor = np.zeros_like(dominant)
                for t in np.flatnonzero(not_wearer):
                    not_actor[t] = hull_mask(other_uv[t], H, W, hand_size(other_uv[t])) > 0
            other_valid = np.asarray(other_valid, dtype=bool) & ~not_wearer
        if other_uv is None or other_valid is None or not np.any(other_valid):
            whole, dominant = (self.detected_hands(clip, hands, dominant, dominant, not_actor=not_actor, dom_dirs=dom_dirs)
                               if self.detector else (dominant, dominant.copy()))
            return (self._skin_arms(clip, hands, whole, not_actor, dominant) if self.skin_arms else whole), dominant
        other_dirs = (None if not self.forearm else hands.other_forearm if given and hands.other_forearm is not None
                      else self.forearm_directions(clip, other_uv, other_valid, other_hand))
        other = self.hand_masks(clip, other_uv, other_valid, other_hand, other_dirs)
        # where the two arms' masks overlap (GrabCut grows over the same skin), a pixel belongs
        # to the arm whose sure-foreground seeds (skeleton and forearm axis) are nearer
        for t in np.flatnonzero(np.any(dominant & other, axis=(1, 2))):
            dirs = None if not self.forearm else (other_dirs[t], dom_dirs[t])
            dominant[t] &= ~(other[t] & self.nearer(clip.rgb[t], other_uv[t], other_hand, hands.keypoints_2d[t], hands.hand, dirs))
        whole = dominant | other
        if self.detector is not None:
            whole, dominant = self.detected_hands(clip, hands, whole, dominant, not_actor=not_actor, dom_dirs=dom_dirs)
        if self.skin_arms:
            whole = self._skin_arms(clip, hands, whole, not_actor, dominant)
        return whole, dominant

    def clip_forearms(self, clip: ClipFrames, hands: HandTrack) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The forearm directions `split_masks` takes for the dominant hand and the other (the
        wearer's frames of it, `hands.other_not_wearer` judged already), over the whole clip; None
        without `forearm`. Each run of a track's frames is one path through its fans
        (`forearm_directions`), so a caller that masks the clip window by window passes these
        (`ActorHandTrack.forearm`) instead of letting each window choose within its own frames:
        cut at a window's edge, a run's path chose other directions there (the seed-5-like
        synthetic clip of tests/tasks/test_stream_chunks.py: a frame's mask IoU 0.974 with the
        whole clip's)."""
        if not self.forearm:
            return None
        dom = self.forearm_directions(clip, hands.keypoints_2d, hands.valid, hands.hand)
        other_uv, other_valid = getattr(hands, "other_keypoints_2d", None), getattr(hands, "other_valid", None)
        if other_uv is None or other_valid is None:
            return dom, None
        other_valid = np.asarray(other_valid, dtype=bool)
        not_wearer = getattr(hands, "other_not_wearer", None)
        if not_wearer is not None:
            other_valid = other_valid & ~np.asarray(not_wearer, dtype=bool)
        return dom, self.forearm_directions(clip, other_uv, other_valid, OTHER_SIDE.get(hands.hand))

    def learn_skin(self, clip: ClipFrames, hands: HandTrack) -> skin_colour.SkinModel | None:
        """The clip's skin colour (`segmentation.skin.learn_skin`) from its tracked hands: the
        dominant one and the other where it is the wearer's (`hands.other_not_wearer`), on up to
        `SKIN_SAMPLE_FRAMES` frames spread over the clip; the background is what lies outside
        their seed regions (hand, forearm band, ring: `seeds`, the forearm along its prior). `clip`
        may be lazy: only the sampled frames are read."""
        W, H = clip.size
        tracks = [(np.asarray(hands.keypoints_2d, np.float64), np.asarray(hands.valid, bool), hands.hand)]
        other_uv, other_valid = getattr(hands, "other_keypoints_2d", None), getattr(hands, "other_valid", None)
        if other_uv is not None and other_valid is not None:
            ok = np.asarray(other_valid, bool)
            not_wearer = getattr(hands, "other_not_wearer", None)
            if not_wearer is not None:
                ok = ok & ~np.asarray(not_wearer, bool)
            tracks.append((np.asarray(other_uv, np.float64), ok, OTHER_SIDE.get(hands.hand)))
        seen = np.zeros(len(tracks[0][1]), bool)
        for _, v, _ in tracks:
            seen |= v
        idx = np.flatnonzero(seen)
        if idx.size == 0:
            return None
        idx = idx[spread(0, idx.size, skin_colour.SKIN_SAMPLE_FRAMES)]

        def sample(t: int):
            rgb = np.asarray(clip.rgb[t])
            on_skin, near = np.zeros((H, W), bool), np.zeros((H, W), bool)
            for uv, v, hand in tracks:
                if v[t]:
                    d = self.forearm_direction(uv[t], H, W, hand) if self.forearm else None
                    on_skin |= skin_colour.bone_mask(uv[t], H, W, round(self.bone_width * hand_size(uv[t])))
                    near |= self.seeds(uv[t], H, W, d) != cv2.GC_BGD
            return rgb, on_skin, ~near

        areas = [skin_colour.hull_area(uv[t]) for uv, v, _ in tracks for t in np.flatnonzero(v)]
        return skin_colour.learn_skin(thread_map(sample, idx.tolist(), self.workers), float(np.median(areas)))

    def _skin_arms(self, clip: ClipFrames, hands: HandTrack, whole: np.ndarray, not_actor: np.ndarray | None,
                   dominant: np.ndarray) -> np.ndarray:
        """`whole` grown by the arms of `segmentation.skin.wearer_arms` in every frame, then by those
        that continue a neighbouring frame's arms other than the dominant one (`near`)."""
        model = self.skin_model if self.skin_model is not None else self.learn_skin(clip, hands)
        self.skin_grown = np.zeros(len(whole), bool)
        if model is None:
            return whole
        rgb = clip.rgb

        def arms(t: int, near: np.ndarray | None = None) -> np.ndarray:
            return skin_colour.wearer_arms(model, np.asarray(rgb[t]), whole[t], None if not_actor is None else not_actor[t],
                                           near=near)

        grown = thread_map(arms, range(len(whole)), self.workers)
        # then each frame's arms carried to the next frame and back (`skin.wearer_arms`' `near`): an
        # arm whose end at the border is in shadow in this frame was whole in the one before
        n = len(whole)
        for order in (range(1, n), range(n - 2, -1, -1)):
            for t in order:
                prev = t - 1 if order.step == 1 else t + 1
                # the neighbour's skin arms, and its other arms (not the dominant one) where this
                # frame has none: an arm the detector lost here (beside one it found are the things
                # that hand holds, the kitchen plate's rim)
                seen = grown[prev] if (whole[t] & ~dominant[t]).any() else grown[prev] | (whole[prev] & ~dominant[prev])
                if seen.any():
                    grown[t] = grown[t] | arms(t, near=skin_colour.grown_arms(seen))
        out = whole.copy()
        for t, g in enumerate(grown):
            if g.any():
                out[t] |= g
                self.skin_grown[t] = True
        return out

    def other_not_wearer(self, clip: ClipFrames, hands: HandTrack) -> np.ndarray | None:
        """(T,) bool: the frames of `hands`' other-hand track (`ActorHandTrack`) judged not the
        wearer's (`not_wearer_frames`, with the opposite side's forearm prior), or None without that track."""
        uv, valid = getattr(hands, "other_keypoints_2d", None), getattr(hands, "other_valid", None)
        if uv is None or valid is None:
            return None
        return self.not_wearer_frames(clip, uv, valid, OTHER_SIDE.get(hands.hand))

    def not_wearer_frames(self, clip: ClipFrames, uv: np.ndarray, valid: np.ndarray, hand: str | None) -> np.ndarray:
        """(T,) bool: the frames of a hand track (keypoints (T, 21, 2), valid (T,)) that are not the
        wearer's hand. Each run of consecutive valid frames is judged on up to `WEARER_SAMPLES` of
        its frames, spread over it: the run is not the wearer's where the hand's mask reaches the
        image border in fewer than `WEARER_BORDER_SHARE` of them (module docstring). All False
        without `wearer_at_border`. `clip` may be lazy: only the sampled frames are read."""
        valid = np.asarray(valid, dtype=bool)
        out = np.zeros(len(valid), bool)
        if not self.wearer_at_border or not valid.any():
            return out
        uv = np.asarray(uv, dtype=np.float64)
        edges = np.diff(np.r_[0, valid.astype(np.int8), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            frames = spread(a, b, WEARER_SAMPLES).tolist()
            reach = thread_map(lambda t: reaches_border(self.frame_mask(np.asarray(clip.rgb[t]), uv[t], hand), uv[t]), frames, self.workers)
            if np.mean(reach) < WEARER_BORDER_SHARE:
                log.info("grabcut: clip %s: the other hand's track in frames %d-%d reaches the image border in %d of %d "
                         "frames looked at: not the wearer's arm (an object the detector took for a hand), not masked",
                         clip.clip_id, a, b - 1, int(np.sum(reach)), len(frames))
                out[a:b] = True
        return out

    def nearer(self, rgb: np.ndarray, uv_a: np.ndarray, hand_a: str | None, uv_b: np.ndarray, hand_b: str | None,
               directions: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """(H, W) bool: pixels nearer hand a's sure-foreground seeds (skeleton, forearm axis) than
        hand b's; `directions` the two forearms' (default, or where one is None: that one's
        `forearm_direction` in this frame)."""
        H, W = rgb.shape[:2]
        dist = []
        for i, (uv, hand) in enumerate(((uv_a, hand_a), (uv_b, hand_b))):
            uv = np.asarray(uv, dtype=np.float64)
            d = None
            if self.forearm:
                d = directions[i] if directions is not None else None
                d = self.forearm_direction(uv, H, W, hand, rgb) if d is None else d
            sure = (self.seeds(uv, H, W, d) == cv2.GC_FGD).astype(np.uint8)
            dist.append(cv2.distanceTransform(1 - sure, cv2.DIST_L2, 3))
        return dist[0] < dist[1]

    def _detect(self, clip: ClipFrames, rgb: np.ndarray, tiles: bool = False) -> list:
        """Per frame, the detector's hands with a score of at least `detect_score`; with `tiles`
        also those found in the parts of the frame of `detect_tiles` (the hands backend's crop
        pass, `MediaPipeHands.detect`, on every frame; every detection kept as found, duplicates
        and hands a tile cuts too: whatever part of a hand the detector finds is to be masked)."""
        from embodiswap.models.hands.mediapipe import MediaPipeHands

        det = MediaPipeHands(video_mode=False, num_hands=4, min_detection_confidence=self.detect_score,
                             min_presence_confidence=self.detect_score, crop_tiles=self.detect_tiles if tiles else (),
                             crop_when="always", crop_one_per_hand=False, workers=self.workers,
                             mirror_pass=False)  # masks: which hand a fit is does not matter
        found = det.detect(ClipFrames(clip.clip_id, rgb, clip.K, clip.fps))
        return [[d for d in ds if d.score >= self.detect_score] for ds in found]

    def detected_hands(self, clip: ClipFrames, hands: HandTrack, whole: np.ndarray, dominant: np.ndarray,
                       not_actor: np.ndarray | None = None, dom_dirs: np.ndarray | None = None,
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Grow the masks by the hands a detector finds that the tracks missed (module docstring).

        `not_actor` (T, H, W) bool: where a track found not to be the wearer's lies (what the
        detector finds there is that object again, and stays). `dom_dirs` (T, 2): the dominant
        track's forearm directions (`forearm_directions`, as its mask was made with), so that a
        found hand is parted from the dominant arm along the same forearm (default: the frame's own)."""
        from embodiswap.models.hands.mediapipe import MissingModelError

        rgb = np.asarray(clip.rgb)
        T, H, W = whole.shape
        whole, dominant = whole.copy(), dominant.copy()
        try:
            found = self._detect(clip, rgb, tiles=True)
        except (MissingModelError, ImportError) as e:
            if not self._warned:
                log.warning("grabcut: no detector pass for hands the tracks missed (%s)", str(e).split(". ")[0])
                self._warned = True
            return whole, dominant
        dom_uv = np.asarray(hands.keypoints_2d, dtype=np.float64)
        dom_valid = np.asarray(hands.valid, dtype=bool)

        def add(t: int, uv: np.ndarray, grow: float) -> None:
            hand = "right" if uv[WRIST, 0] >= W / 2 else "left"
            m = self.frame_mask(rgb[t], uv, hand)
            if grow > 0:
                m |= hull_mask(uv, H, W, grow * hand_size(uv)) > 0
            whole[t] |= m
            if not dom_valid[t]:
                return
            if np.linalg.norm(uv[WRIST] - dom_uv[t, WRIST]) < 0.75 * hand_size(dom_uv[t]):
                dominant[t] |= m  # the dominant hand re-found: its mask is what the robot replaces
            else:  # another hand: what of it is nearer its own seeds is not the robot's
                dirs = None if dom_dirs is None else (None, dom_dirs[t])
                dominant[t] &= ~(m & self.nearer(rgb[t], uv, hand, dom_uv[t], hands.hand, dirs))

        def first(t: int) -> None:  # frame t's rows only: the frames run on threads
            for d in found[t]:
                if finger_angle_deg(d.uv) > self.max_finger_angle_deg:
                    continue  # hanging down: not the wearer's hand
                p = np.round(d.uv).astype(int)
                inside = (p[:, 0] >= 0) & (p[:, 0] < W) & (p[:, 1] >= 0) & (p[:, 1] < H)
                if not_actor is not None and inside.any() and not_actor[t][p[inside, 1], p[inside, 0]].mean() >= 0.5:
                    continue  # on a track found not to be the wearer's
                covered = whole[t][p[inside, 1], p[inside, 0]].sum() / max(1, inside.sum())
                if inside.sum() == 0 or covered < self.detect_covered:
                    add(t, d.uv, 0.0)

        def again_at(t: int) -> None:
            for d in again[t]:
                # a hand left over touches the mask; one found elsewhere is the filling's or
                # the background's (a cushion), not the actor's
                if (whole[t] & (hull_mask(d.uv, H, W, 0.5 * hand_size(d.uv)) > 0)).any():
                    add(t, d.uv, self.recheck_grow)

        thread_map(first, [t for t in range(T) if found[t]], self.workers)
        for _ in range(self.recheck):
            filled = np.stack(thread_map(lambda t: fill_masked(rgb[t], whole[t]) if whole[t].any() else rgb[t], range(T), self.workers))
            again = self._detect(clip, filled)
            if not any(again):
                break
            thread_map(again_at, [t for t in range(T) if again[t]], self.workers)
        return whole, dominant

    def __call__(self, clip: ClipFrames, hands: HandTrack) -> np.ndarray:
        return self.split_masks(clip, hands)[0]


FOREARM_TIE = 0.1
"""Forearm directions scoring within this of a frame's best are ties (`forearm_fan`'s scores lie in [0, 1])."""

PRIOR_WEIGHT = 0.3
"""A path's cost per radian from each frame's prior, against 1 per radian of turn between frames
(one frame alone takes the tie nearest its prior, as before). Measured on `make bench`'s seven
clips (grabcut IoU on true / MediaPipe keypoints; one frame at a time: 0.803 / 0.625): 0.001 (the
turn alone) 0.825 / 0.613, a straight wrong edge of the fan held through a clip's first frames;
1.0: 0.802 / 0.614; 0.3: 0.821 / 0.633."""


def _fan_path(fans: list) -> list[int]:
    """The index of each frame's chosen direction for consecutive frames' fans [(angles, scores,
    prior angle)]: only a frame's ties (within FOREARM_TIE of its best) can be chosen, and of those
    paths the one with the least turn between consecutive frames plus PRIOR_WEIGHT x its distance
    from the priors (Viterbi)."""
    def wrap(x):
        return np.abs((x + np.pi) % (2 * np.pi) - np.pi)

    ties = [np.flatnonzero(s >= s.max() - FOREARM_TIE) for _, s, _ in fans]
    cost = PRIOR_WEIGHT * wrap(fans[0][0][ties[0]] - fans[0][2])
    back = []
    for i in range(1, len(fans)):
        prev, cur = fans[i - 1][0][ties[i - 1]], fans[i][0][ties[i]]
        total = cost[:, None] + wrap(cur[None, :] - prev[:, None])  # (from, to)
        back.append(np.argmin(total, axis=0))
        cost = total.min(axis=0) + PRIOR_WEIGHT * wrap(cur - fans[i][2])
    k = int(np.argmin(cost))
    path = [k]
    for b in reversed(back):
        k = int(b[k])
        path.append(k)
    return [int(ties[i][j]) for i, j in enumerate(reversed(path))]


def spread(start: int, stop: int, k: int) -> np.ndarray:
    """At most k integers of range(start, stop), evenly spread over it, both ends included."""
    return np.unique(np.linspace(start, stop - 1, min(k, stop - start)).round().astype(int))


def hand_size(uv: np.ndarray) -> float:
    """Wrist to middle knuckle in pixels (at least 4)."""
    return max(float(np.linalg.norm(uv[MIDDLE_MCP] - uv[WRIST])), 4.0)


def reaches_border(mask: np.ndarray, uv: np.ndarray) -> bool:
    """Whether the part of `mask` (H, W) bool at a hand (keypoints uv (21, 2) pixels: the mask's
    components that meet their hull grown by half the hand's size) comes within `BORDER_MARGIN`
    of the image's border."""
    H, W = mask.shape
    n, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    at_hand = np.unique(comp[(hull_mask(uv, H, W, 0.5 * hand_size(uv)) > 0) & mask])
    at_hand = at_hand[at_hand > 0]
    if at_hand.size == 0:
        return False
    e = max(3, int(round(BORDER_MARGIN * W)))
    edge = np.concatenate([comp[:e].ravel(), comp[-e:].ravel(), comp[:, :e].ravel(), comp[:, -e:].ravel()])
    return bool(np.isin(at_hand, edge).any())


def hull_mask(uv: np.ndarray, height: int, width: int, grow_px: float) -> np.ndarray:
    """(H, W) uint8: the keypoints' convex hull grown by `grow_px` pixels."""
    m = np.zeros((height, width), np.uint8)
    cv2.fillConvexPoly(m, cv2.convexHull(np.round(np.clip(uv, -1e5, 1e5)).astype(np.int32)), 1)
    g = int(round(grow_px))
    if g > 0:
        m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * g + 1,) * 2))
    return m


def fill_masked(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The frame with the masked pixels filled from around them (OpenCV Telea at half size)."""
    H, W = mask.shape
    small = cv2.resize(rgb, (max(1, W // 2), max(1, H // 2)), interpolation=cv2.INTER_AREA)
    m = cv2.resize(mask.astype(np.uint8), small.shape[1::-1], interpolation=cv2.INTER_NEAREST)
    m = cv2.dilate(m, np.ones((3, 3), np.uint8))
    filled = cv2.resize(cv2.inpaint(small, m, 3, cv2.INPAINT_TELEA), (W, H), interpolation=cv2.INTER_LINEAR)
    out = rgb.copy()
    out[mask] = filled[mask]
    return out


def keep_seeded(mask: np.ndarray, sure: np.ndarray) -> np.ndarray:
    """Keep the connected components of `mask` (uint8) that touch a sure-foreground pixel."""
    n, comp = cv2.connectedComponents(mask, connectivity=8)
    if n <= 2:
        return mask
    keep = np.unique(comp[sure & (mask > 0)])
    keep = keep[keep > 0]
    return np.isin(comp, keep).astype(np.uint8)


def _shift(mask: np.ndarray, dxy: np.ndarray) -> np.ndarray:
    M = np.array([[1.0, 0.0, dxy[0]], [0.0, 1.0, dxy[1]]])
    return cv2.warpAffine(mask.astype(np.uint8), M, mask.shape[::-1], flags=cv2.INTER_NEAREST) > 0


def temporal_vote(masks: np.ndarray, uv: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Majority of three: each valid frame's mask with its two valid neighbours'.

    A neighbour's mask is first shifted by the hand's mean 2D keypoint motion between the two
    frames, so a moving hand is not smeared. A frame with fewer than two valid neighbours (a
    run's end) keeps its own mask; frames without a hand stay empty.
    """
    T = len(masks)
    out = masks.copy()
    for t in np.flatnonzero(valid):
        if not (0 < t < T - 1 and valid[t - 1] and valid[t + 1]):
            continue
        votes = masks[t].astype(np.uint8)
        for s in (t - 1, t + 1):
            votes += _shift(masks[s], uv[t].mean(0) - uv[s].mean(0))
        out[t] = votes >= 2
    return out
