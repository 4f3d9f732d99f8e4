"""The embedded CPU hand backend: MediaPipe's hand landmarker, lifted to metric 3D and tracked.

Per frame the landmarker gives up to `num_hands` hands as 21 image keypoints (the MANO /
OpenPose order of `KEYPOINT_NAMES`) and 21 metric, hand-centred "world" landmarks. Each hand is
placed in the camera frame by fitting the world landmarks to the image keypoints with K
(`lifting.lift_to_camera`). Hands are linked over time by position, labelled left or right by
the egocentric side prior and the back-of-hand view (the detector's own label is unreliable:
it assumes a mirrored selfie image and was wrong on our real photo and synthetic clips; its 3D
landmarks only repeat that label), and the dominant hand of the clip is kept,
smoothed, with short gaps filled.

The model bundle is built at set-up time by `make mediapipe-model`
(`python -m embodiswap.models.hands.build_mediapipe_model`); nothing downloads at run time.
"""

from __future__ import annotations

import os
import re
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from embodiswap.models.hands.build_mediapipe_model import DEFAULT_OUT as DEFAULT_MODEL_PATH
from embodiswap.models.hands.lifting import (
    MIDDLE_MCP,
    ActorHandTrack,
    WRIST,
    Detection,
    agree_chirality,
    consistent_orientation,
    Track,
    associate,
    backproject,
    chirality,
    dorsal_cue,
    lift_to_camera,
    side_cue,
    smooth_hand_depth,
    smooth_valid,
)
from embodiswap.models.optional import require
from embodiswap.models.protocols import ClipFrames, HandTrack

HANDS = ("left", "right")


VERBOSE_ENV = "EMBODISWAP_VERBOSE"
"""Set (to anything but "" or "0") by `--verbose`: MediaPipe's native log lines then reach the terminal."""


NATIVE_LOG_LINE = re.compile(r"^(?:[IWEF]\d{4} \d\d:\d\d:\d+\.\d+ +\d+ |INFO: |WARNING: |ERROR: )")
"""What MediaPipe / TensorFlow Lite's C++ loggers print: absl's `W0000 00:00:1797750570.645188  1010
file.cc:12] ...` and `WARNING: Logging before InitGoogle() ...`, TFLite's `INFO: [file.cc:43] ...`,
`INFO: Created TensorFlow Lite XNNPACK delegate for CPU.` and `WARNING: Read-only tensor ...`.
None of our own messages starts so."""


@contextmanager
def native_logs_hidden():
    """Hide what MediaPipe / TensorFlow Lite's C++ code prints (`INFO: [environment.cc...]`,
    `W0000 ...`) inside the block, unless `EMBODISWAP_VERBOSE` is set.

    Their loggers ignore GLOG_minloglevel / TF_CPP_MIN_LOG_LEVEL, so the process's stdout and
    stderr file descriptors are pointed at a file for the block; afterwards every line that is
    not one of theirs (`NATIVE_LOG_LINE`: what other threads printed meanwhile) is written back.
    """
    if os.environ.get(VERBOSE_ENV, "") not in ("", "0"):
        yield
        return
    from embodiswap.robots._pybullet import quiet_fds

    with quiet_fds(keep=lambda line: not NATIVE_LOG_LINE.match(line)):
        yield


class MissingModelError(FileNotFoundError):
    """The MediaPipe hand landmarker bundle has not been built."""


class MediaPipeHands:
    """MediaPipe hand landmarker + metric lift + tracking + geometric handedness.

    Args:
        model_path: the `hand_landmarker.task` bundle; default
            `<venv>/share/embodiswap/hand_landmarker.task`, where `make mediapipe-model` puts it.
        hand: "left", "right", or "auto" (the clip's source hand if it says, else the hand
            present in most frames, the more moving one when both are about equally present).
        num_hands: most hands looked for per frame.
        min_detection_confidence: palm detector threshold. Low (0.2) because egocentric hands
            are often cut by the border; false positives die in tracking (`min_track_frames`).
        min_presence_confidence: landmark model's hand-presence threshold.
        min_tracking_confidence: threshold to keep following a hand between frames.
        video_mode: use MediaPipe's video mode (reuses the previous frame's hand region; finds
            more hands in a clip) instead of independent images.
        max_side_px: frames larger than this are shrunk for the detector (it works at 192-224 px
            inside anyway); keypoints come back at full resolution.
        refine_rotation: refine the 3D fit's rotation by PnP (see `lift_to_camera`).
        smooth_sigma_frames: Gaussian smoothing of keypoints over time (0 = off).
            2 frames, with the depth smoothing below: on 15 synthetic clips (seeds 1, 2, 5; cached
            detections) the label error went from 86 mm / 25.2 deg to 57 mm / 23.3 deg (mean over clips
            with labels; sigma 1 and no depth smoothing before).
        fill_gap_frames: gaps of at most this many frames inside a track are interpolated
            (marked valid, with half the neighbours' confidence); longer gaps stay invalid.
        min_track_frames: tracks shorter than this are dropped as false detections (clips
            shorter than this keep every track).
        fix_chirality: re-lift detections whose metric shape is of the other hand than the
            track's label with the mirrored shape (fixes palm-normal flips).
        orientation_flip_deg: frames whose hand orientation jumps more than this away from the
            clip's main run are marked invalid (temporal consistency; 0 = off).
        depth_smooth_sigma_frames: Gaussian smoothing of the hand's distance along the track,
            after a running median of `depth_median_frames` (`lifting.smooth_hand_depth`; 0 and
            1 turn them off).
    """

    def __init__(
        self,
        model_path: str | Path | None = None,
        hand: str = "auto",
        num_hands: int = 2,
        min_detection_confidence: float = 0.2,
        min_presence_confidence: float = 0.2,
        min_tracking_confidence: float = 0.3,
        video_mode: bool = True,
        max_side_px: int = 960,
        refine_rotation: bool = True,
        smooth_sigma_frames: float = 2.0,
        fill_gap_frames: int = 3,
        min_track_frames: int = 3,
        fix_chirality: bool = True,
        orientation_flip_deg: float = 90.0,
        depth_smooth_sigma_frames: float = 3.0,
        depth_median_frames: int = 7,
    ) -> None:
        self.depth_smooth_sigma_frames = depth_smooth_sigma_frames
        self.depth_median_frames = depth_median_frames
        self.fix_chirality = fix_chirality
        self.orientation_flip_deg = orientation_flip_deg
        if hand not in (*HANDS, "auto"):
            raise ValueError(f"hand must be 'left', 'right' or 'auto', not {hand!r}")
        self.model_path = Path(model_path) if model_path is not None else DEFAULT_MODEL_PATH
        self.hand = hand
        self.num_hands = num_hands
        self.thresholds = (min_detection_confidence, min_presence_confidence, min_tracking_confidence)
        self.video_mode = video_mode
        self.max_side_px = max_side_px
        self.refine_rotation = refine_rotation
        self.smooth_sigma_frames = smooth_sigma_frames
        self.fill_gap_frames = fill_gap_frames
        self.min_track_frames = min_track_frames

    # ------------------------------------------------------------------ detector

    def _landmarker(self):
        require("mediapipe", what="the 'mediapipe' hands backend")
        from mediapipe.tasks.python import vision
        from mediapipe.tasks.python.core import base_options

        if not self.model_path.is_file():
            raise MissingModelError(
                f"the 'mediapipe' hands backend needs the hand landmarker bundle {self.model_path}, which does not "
                "exist. Build it (no weights download at run time) with `make mediapipe-model`, i.e. "
                f"`python -m embodiswap.models.hands.build_mediapipe_model --out {self.model_path}` (it takes the "
                "two hand models out of the mediapipe 0.10.21 wheel from PyPI), or pass model_path=<your .task file>"
            )
        det, pres, trk = self.thresholds
        options = vision.HandLandmarkerOptions(
            base_options=base_options.BaseOptions(model_asset_path=str(self.model_path)),
            running_mode=vision.RunningMode.VIDEO if self.video_mode else vision.RunningMode.IMAGE,
            num_hands=self.num_hands,
            min_hand_detection_confidence=det,
            min_hand_presence_confidence=pres,
            min_tracking_confidence=trk,
        )
        return vision.HandLandmarker.create_from_options(options)

    def detect(self, clip: ClipFrames) -> list[list[Detection]]:
        """Every hand of every frame, lifted to the camera frame (no tracking yet)."""
        import mediapipe as mp

        W, H = clip.size
        K = np.asarray(clip.K, dtype=np.float64)
        scale = min(1.0, self.max_side_px / max(W, H))
        per_frame: list[list[Detection]] = []
        with native_logs_hidden():
            landmarker = self._landmarker()
        try:
            for t, frame in enumerate(clip.rgb):
                if scale < 1.0:
                    frame = cv2.resize(frame, (round(W * scale), round(H * scale)), interpolation=cv2.INTER_AREA)
                image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(frame))
                # every frame: the palm model warns on the first frame, the landmark model on the first
                # frame with a palm, and LiteRT on the first input it finds misaligned (any frame)
                with native_logs_hidden():
                    if self.video_mode:
                        result = landmarker.detect_for_video(image, int(round(t * 1000.0 / max(clip.fps, 1e-3))))
                    else:
                        result = landmarker.detect(image)
                dets = []
                for lms, world, label in zip(result.hand_landmarks, result.hand_world_landmarks, result.handedness):
                    # normalised image coordinates -> pixels with centres at integers (K's convention)
                    uv = np.array([[p.x * W - 0.5, p.y * H - 0.5] for p in lms], dtype=np.float64)
                    world_m = np.array([[p.x, p.y, p.z] for p in world], dtype=np.float64)
                    lift = lift_to_camera(uv, world_m, K, refine_rotation=self.refine_rotation)
                    if not np.isfinite(lift.reprojection_px):
                        continue
                    hand_px = np.linalg.norm(uv[MIDDLE_MCP] - uv[WRIST]) + 1e-6
                    fit = 1.0 / (1.0 + (lift.reprojection_px / (0.25 * hand_px)) ** 2)
                    score = float(label[0].score) if label else 1.0
                    dets.append(Detection(t, uv, lift.keypoints_3d, score * fit, chirality(world_m), side_cue(uv, W),
                                          dorsal_cue(uv), world_m))
                per_frame.append(dets)
        finally:
            with native_logs_hidden():
                landmarker.close()
        return per_frame

    # ------------------------------------------------------------------ clip

    def __call__(self, clip: ClipFrames) -> HandTrack:
        per_frame = self.detect(clip)
        return track_hands(
            per_frame,
            num_frames=clip.num_frames,
            width=clip.size[0],
            K=np.asarray(clip.K, dtype=np.float64),
            hand=self.hand if self.hand != "auto" else (clip.hand or "auto"),
            fps=clip.fps,
            smooth_sigma_frames=self.smooth_sigma_frames,
            fill_gap_frames=self.fill_gap_frames,
            min_track_frames=self.min_track_frames,
            fix_chirality=self.fix_chirality,
            refine_rotation=self.refine_rotation,
            orientation_flip_deg=self.orientation_flip_deg,
            depth_smooth_sigma_frames=self.depth_smooth_sigma_frames,
            depth_median_frames=self.depth_median_frames,
        )


def label_tracks(tracks: list[Track]) -> list[str]:
    """Left/right for each track: by its handedness score, two hands seen together differ.

    Tracks are labelled most certain first; a track that shares most of its frames with an
    already labelled track of the same label takes the other label (one person has one hand
    of each), unless that clashes too.
    """
    order = sorted(range(len(tracks)), key=lambda i: -abs(tracks[i].handedness_score()))
    labels: dict[int, str] = {}
    for i in order:
        frames = {d.frame for d in tracks[i].detections}
        label = "right" if tracks[i].handedness_score() >= 0 else "left"

        def clash(lab: str) -> bool:
            return any(
                labels[j] == lab and len(frames & {d.frame for d in tracks[j].detections}) > 0.5 * len(frames)
                for j in labels
            )

        if clash(label) and not clash(HANDS[1 - HANDS.index(label)]):
            label = HANDS[1 - HANDS.index(label)]
        labels[i] = label
    return [labels[i] for i in range(len(tracks))]


def track_hands(
    per_frame: list[list[Detection]],
    *,
    num_frames: int,
    width: int,
    K: np.ndarray,
    hand: str = "auto",
    fps: float = 30.0,
    smooth_sigma_frames: float = 2.0,
    fill_gap_frames: int = 3,
    min_track_frames: int = 3,
    fix_chirality: bool = True,
    refine_rotation: bool = True,
    orientation_flip_deg: float = 90.0,
    depth_smooth_sigma_frames: float = 3.0,
    depth_median_frames: int = 7,
) -> HandTrack:
    """Turn per-frame detections into the dominant hand's track (see `MediaPipeHands`).

    With `fix_chirality`, a detection whose metric shape is of the other hand than its track's
    label is lifted again with the mirrored shape (`lifting.agree_chirality`): the detector's
    own left/right is often wrong, and with it the depth order of the keypoints. With
    `orientation_flip_deg`, the dominant hand's frames whose hand orientation jumps away from
    the clip's main run by more than that are marked invalid (`lifting.consistent_orientation`).
    The dominant hand's distance is smoothed along the track (`lifting.smooth_hand_depth`).
    """
    T = num_frames
    tracks = associate(per_frame, width)
    keep = min(min_track_frames, T)
    tracks = [tr for tr in tracks if len(tr.detections) >= keep]
    labels = label_tracks(tracks)

    per_hand: dict[str, list[Detection | None]] = {h: [None] * T for h in HANDS}
    for tr, lab in zip(tracks, labels):
        for d in tr.detections:
            if fix_chirality:
                d = agree_chirality(d, lab, K, refine_rotation=refine_rotation)
            cur = per_hand[lab][d.frame]
            if cur is None or d.score > cur.score:
                per_hand[lab][d.frame] = d

    if hand == "auto":
        hand = dominant_hand(per_hand, fps)

    def arrays(dets: list[Detection | None], label: str, check: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        uv = np.zeros((T, 21, 2))
        z = np.ones((T, 21))
        conf = np.zeros(T)
        valid = np.zeros(T, dtype=bool)
        for t, d in enumerate(dets):
            if d is not None:
                uv[t], z[t], conf[t], valid[t] = d.uv, d.xyz[:, 2], d.score, True
        if check and orientation_flip_deg and valid.any():
            # temporal consistency, on the raw detections (before gaps are filled and smoothed):
            # runs of frames whose palm normal the detector flipped are dropped
            from embodiswap.robots.retarget import hand_frame

            R = hand_frame(backproject(uv, np.maximum(z, 1e-3), K), label)[0][:, :3, :3]
            valid &= consistent_orientation(R, valid, orientation_flip_deg)
        uv, z, conf, valid = fill_gaps(uv, z, conf, valid, fill_gap_frames)
        if depth_smooth_sigma_frames > 0 or depth_median_frames > 1:
            z = smooth_hand_depth(z, valid, depth_smooth_sigma_frames, depth_median_frames)
        if smooth_sigma_frames > 0:
            uv = smooth_valid(uv, valid, smooth_sigma_frames)
            z = smooth_valid(z, valid, smooth_sigma_frames)
        xyz = backproject(uv, np.maximum(z, 1e-3), K)
        uv[~valid], xyz[~valid] = 0.0, 0.0
        return uv, xyz, conf, valid

    uv, xyz, conf, valid = arrays(per_hand[hand], hand, True)
    other = HANDS[1 - HANDS.index(hand)]
    other_uv, _, _, other_valid = arrays(per_hand[other], other, False)
    return ActorHandTrack(
        keypoints_2d=uv.astype(np.float32),
        keypoints_3d=xyz.astype(np.float32),
        valid=valid,
        camera_pose=np.tile(np.eye(4), (T, 1, 1)),
        hand=hand,
        confidence=np.clip(conf, 0, 1).astype(np.float32),
        other_keypoints_2d=other_uv.astype(np.float32),
        other_valid=other_valid,
    )


def dominant_hand(per_hand: dict[str, list[Detection | None]], fps: float) -> str:
    """The hand present in most frames; within 10% of each other, the one whose wrist moves more."""
    presence = {h: sum(d is not None for d in v) for h, v in per_hand.items()}

    def motion_m(h: str) -> float:
        wrists = [d.xyz[WRIST] for d in per_hand[h] if d is not None]
        return float(sum(np.linalg.norm(b - a) for a, b in zip(wrists, wrists[1:])))

    a, b = presence["left"], presence["right"]
    if max(a, b) == 0:
        return "right"
    if abs(a - b) <= 0.1 * max(a, b):
        return "left" if motion_m("left") > motion_m("right") else "right"
    return "left" if a > b else "right"


def fill_gaps(
    uv: np.ndarray, z: np.ndarray, conf: np.ndarray, valid: np.ndarray, max_gap: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Linearly interpolate runs of at most `max_gap` invalid frames between two valid ones."""
    uv, z, conf, valid = uv.copy(), z.copy(), conf.copy(), valid.copy()
    idx = np.flatnonzero(valid)
    for a, b in zip(idx, idx[1:]):
        gap = b - a - 1
        if 0 < gap <= max_gap:
            for t in range(a + 1, b):
                w = (t - a) / (b - a)
                uv[t] = (1 - w) * uv[a] + w * uv[b]
                z[t] = (1 - w) * z[a] + w * z[b]
                conf[t] = 0.5 * min(conf[a], conf[b])
                valid[t] = True
    return uv, z, conf, valid
