"""The embedded CPU hand backend: MediaPipe's hand landmarker, lifted to metric 3D and tracked.

Per frame the landmarker gives up to `num_hands` hands as 21 image keypoints (the MANO /
OpenPose order of `KEYPOINT_NAMES`) and 21 metric, hand-centred "world" landmarks. Each hand is
placed in the camera frame by fitting the world landmarks to the image keypoints with K
(`lifting.lift_to_camera`). Hands are linked over time by position, labelled left or right by
the egocentric side prior and the back-of-hand view (the detector's own label is unreliable:
it assumes a mirrored selfie image and was wrong on our real photo and synthetic clips; its 3D
landmarks only repeat that label), and the dominant hand of the clip is kept,
smoothed, with short gaps filled.

Small hands: the palm detector sees the frame at ~192 px, so a hand of ~30 px at 640x480 is
missed; on frames where the whole frame finds no hand (`crop_when`), parts of the frame
(`crop_tiles`, `crop_boxes`) are searched as images too and their hands added, one detection per
hand (`merge_duplicates`). The segment backend's detector pass uses the same crop pass.

The model bundle is built at set-up time by `make mediapipe-model`
(`python -m embodiswap.models.hands.build_mediapipe_model`); nothing downloads at run time.
"""

from __future__ import annotations

import os
import re
from contextlib import contextmanager, nullcontext
from pathlib import Path

import cv2
import numpy as np

from embodiswap.models.hands.build_mediapipe_model import DEFAULT_OUT as DEFAULT_MODEL_PATH
from embodiswap.models.hands.lifting import (
    MIDDLE_MCP,
    REFERENCE_FPS,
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
    finger_angle_deg,
    frames_at,
    lift_to_camera,
    mirrored_back,
    side_cue,
    smooth_hand_depth,
    smooth_valid,
)
from embodiswap.models.optional import require
from embodiswap.models.protocols import ClipFrames, HandTrack
from embodiswap.models.threads import resolve_workers, thread_map

HANDS = ("left", "right")


VERBOSE_ENV = "EMBODISWAP_VERBOSE"
"""Set (to anything but "" or "0") by `--verbose`: MediaPipe's native log lines then reach the terminal."""


NATIVE_LOG_LINE = re.compile(r"^(?:[IWEF]\d{4} \d\d:\d\d:\d+\.\d+ +\d+ |INFO: |WARNING: |ERROR: |\[[\w./-]+\.(?:cc|cpp|h):\d+\] )")
"""What MediaPipe / TensorFlow Lite's C++ loggers print: absl's `W0000 00:00:1797750570.645188  1010
file.cc:12] ...` and `WARNING: Logging before InitGoogle() ...`, TFLite's `INFO: [file.cc:43] ...`,
`INFO: Created TensorFlow Lite XNNPACK delegate for CPU.` and `WARNING: Read-only tensor ...`, and
such a line's `[file.cc:43] ...` alone (TFLite writes its prefix apart: two threads' lines can
split there). None of our own messages starts so."""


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


CROP_TILES: tuple[tuple[float, ...], ...] = ((0.5, 0.0, 3, 0.6), (0.5, 0.4, 3))
"""The hands backend's crops: three half-width tiles across the upper 60% of the frame and three
across the lower 60% (the rows overlap, as the tiles of a row do, so a small hand lies whole
inside one)."""


def crop_boxes(width: int, height: int, tiles) -> list[tuple[int, int, int, int]]:
    """(x0, y0, x1, y1) pixel boxes of `tiles`: per row (width fraction, top fraction, count[,
    height fraction, default down to the bottom]), `count` tiles spread evenly across the width."""
    boxes = []
    for spec in tiles:
        fw, fy, n = float(spec[0]), float(spec[1]), int(spec[2])
        fh = float(spec[3]) if len(spec) > 3 else 1.0 - fy
        w, y0 = int(round(fw * width)), int(round(fy * height))
        y1 = min(height, y0 + int(round(fh * height)))
        if w < 8 or y1 - y0 < 8 or n < 1:
            continue
        for x0 in np.linspace(0, width - w, n).round().astype(int):
            boxes.append((int(x0), y0, int(x0) + w, y1))
    return boxes


def same_hand(a: Detection, b: Detection, overlap: float = 0.3) -> bool:
    """Two detections of one frame are the same hand: their keypoints' bounding boxes overlap by
    at least `overlap` of the smaller box (a crop that sees part of a large hand fits a smaller,
    shifted hand inside it, so keypoint distances alone miss such duplicates)."""
    lo, hi = np.maximum(a.uv.min(0), b.uv.min(0)), np.minimum(a.uv.max(0), b.uv.max(0))
    inter = float(np.prod(np.clip(hi - lo, 0.0, None)))
    area = min(float(np.prod(np.ptp(d.uv, axis=0) + 1.0)) for d in (a, b))
    return inter >= overlap * area


def merge_duplicates(first: list[Detection], more: list[Detection]) -> list[Detection]:
    """One detection per hand: `first` (the whole frame's) as they are, then of `more` (the
    crops') the best scored of each hand that none kept so far is (`same_hand`). The whole
    frame's detection of a hand wins over a crop's: on the synthetic clips a crop that sees part
    of a large hand often fits a smaller hand into it with a higher score."""
    kept = list(first)
    for d in sorted(more, key=lambda d: -d.score):
        if not any(same_hand(d, k) for k in kept):
            kept.append(d)
    return kept


def cut_by_crop(uv: np.ndarray, box: tuple[int, int, int, int], width: int, height: int, margin: float = 0.1) -> bool:
    """The hand's keypoints reach (within `margin` of its size) an edge of the crop that is not
    the frame's: the crop cut the hand, and another crop or the whole frame sees it whole."""
    x0, y0, x1, y1 = box
    m = margin * max(float(np.linalg.norm(uv[MIDDLE_MCP] - uv[WRIST])), 4.0)
    lo, hi = uv.min(0), uv.max(0)
    return bool((x0 > 0 and lo[0] < x0 + m) or (y0 > 0 and lo[1] < y0 + m)
                or (x1 < width and hi[0] > x1 - 1 - m) or (y1 < height and hi[1] > y1 - 1 - m))


class MissingModelError(FileNotFoundError):
    """The MediaPipe hand landmarker bundle has not been built."""


class MediaPipeHands:
    """MediaPipe hand landmarker + metric lift + tracking + geometric handedness.

    The `..._frames` settings count frames at 30 fps: `track_hands` scales them to the clip's
    frame rate (`REFERENCE_FPS`), so they mean the same time at any rate.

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
        fix_chirality: replace detections whose metric shape is of the other hand than the
            track's label by the mirrored frame's fit, else re-lift them with the mirrored shape
            (fixes palm-normal flips).
        orientation_flip_deg: frames whose hand orientation jumps more than this away from the
            clip's main run are marked invalid (temporal consistency; 0 = off).
        depth_smooth_sigma_frames: Gaussian smoothing of the hand's distance along the track,
            after a running median of `depth_median_frames` (`lifting.smooth_hand_depth`; 0 and
            1 turn them off).
        crop_tiles: the landmarker also looks at parts of each frame (`crop_boxes`: (width
            fraction, top as a fraction of the height, count[, height fraction]) per row of
            tiles spread across the width), in image mode, where a hand too small for the palm
            detector's ~192 px view of the whole frame is larger; crop detections join the
            whole frame's before tracking, one per hand (`merge_duplicates`). () turns it off.
        crop_when: "missing": crops only on frames where the whole frame finds no hand;
            "always": on every frame. On the synthetic clips (seed 5, 640x480) "missing" took the
            hands found from 44% to 100% (open) and 36% to 42% (close), pour and place as before,
            cut 0% -> 8% (misfits); "always" the same but cut 0%, and on the real kitchen clip its
            upper crops added false hands that moved the dominant hand from the right to the
            left and put a false detection into its track ("missing": still right).
        crop_one_per_hand: one detection per hand: drop a crop's hands that reach one of its
            inner edges (`cut_by_crop`: a hand the crop cut, fitted smaller inside it; the crops
            overlap by half a tile, so a small hand lies whole in another) and merge duplicates
            (`merge_duplicates`), the whole frame's among themselves too: the landmarker looking
            for two hands can fit one hand twice (the seed-5 synthetic `cut` clip: the copy, in 4
            frames, became a track of its own, was labelled the right hand by `label_tracks` as
            the other of two "left" hands seen together, and the real hand, found in all 36
            frames, went to the other hand; labels in no frame). False keeps every detection as
            found (the segment backend's pass, which masks every part of a hand it finds).
        max_finger_angle_deg: the wearer's arms enter a first-person image from below or the
            sides, so their fingers point up or sideways; a "hand" hanging down is another
            person's or the detector's on an object. Tracks whose median finger direction
            (`lifting.finger_angle_deg`: 0 up, 90 sideways, 180 down) is further than this from
            the image's up are dropped, and a frame whose whole-frame hands all point further is
            searched in crops as if it had found none. Per track, not per detection: the
            kitchen clip's right hand points 121-133 degrees for ten frames while it tips the
            plate. On ../shared/data/video/lavila_ego4d_kitchen_container.gif a blender and a
            toaster's cord (127-147 degrees) were the dominant "hand". 180 keeps every track.
        workers: landmarkers run at once on image-mode work (crops; whole frames too without
            video mode), each in its own thread (default `models.threads.default_workers()`:
            EMBODISWAP_CPU_WORKERS, else 2); 1 runs all in the calling thread. The detections
            do not depend on it.
        mirror_pass: the frames with a hand are looked at once more, mirrored left to right, and
            each hand found there is kept (mirrored back, `lifting.mirrored_back`) with the same
            hand's detection, for `fix_chirality`: where a detection's 3D shape is of the other
            hand than its track's, the landmarker fitted the other hand's keypoints to it (thumb
            and little finger swapped, palm and back: orientation errors near 180 degrees), and
            the mirrored frame's fit, being of the track's hand, is taken instead
            (`lifting.agree_chirality`). It runs the landmarker twice on those frames. On the
            seed-5 synthetic clips through the real-video backends (camera vo), label error
            mm / deg without -> with it: close 52.7 / 18.5 -> 29.6 / 5.8, pour 17.9 / 30.4 ->
            12.7 / 26.6, open 12.4 / 2.0 -> 14.7 / 1.8, place 31.4 / 2.0 -> 31.2 / 2.0, cut
            47.2 / 15.2 -> 45.5 / 47.6 (there the mirrored fit is right, 13-38 degrees off, in 12
            of 36 frames and both fits 120-180 degrees off in the rest: the labels mix the two).
            Choosing the fits over the whole track instead (Viterbi: chirality against steady
            orientation) gave close 44.8 / 21.7, pour 19.0 / 27.9, open 11.5 / 1.6, cut 47.2 /
            15.2, and was left out.
    """

    CHEAP_TO_BUILD = True
    """Its constructor loads nothing: `check_backend_options` builds it to check given options early."""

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
        crop_tiles: tuple[tuple[float, ...], ...] = CROP_TILES,
        crop_when: str = "missing",
        crop_one_per_hand: bool = True,
        max_finger_angle_deg: float = 120.0,
        workers: int | None = None,
        mirror_pass: bool = True,
    ) -> None:
        self.workers = resolve_workers(workers)
        self.mirror_pass = bool(mirror_pass)
        if crop_when not in ("always", "missing"):
            raise ValueError(f"crop_when must be 'always' or 'missing', not {crop_when!r}")
        if not 0.0 < float(max_finger_angle_deg) <= 180.0:
            raise ValueError(f"max_finger_angle_deg must be in (0, 180] degrees (180 keeps every track), not {max_finger_angle_deg!r}")
        self.crop_tiles = tuple(tuple(x) for x in (crop_tiles or ()))
        self.crop_when = crop_when
        self.crop_one_per_hand = crop_one_per_hand
        self.max_finger_angle_deg = float(max_finger_angle_deg)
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

    def _landmarker(self, video_mode: bool | None = None):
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
            running_mode=vision.RunningMode.VIDEO if (self.video_mode if video_mode is None else video_mode) else vision.RunningMode.IMAGE,
            num_hands=self.num_hands,
            min_hand_detection_confidence=det,
            min_hand_presence_confidence=pres,
            min_tracking_confidence=trk,
        )
        return vision.HandLandmarker.create_from_options(options)

    def detect(self, clip: ClipFrames) -> list[list[Detection]]:
        """Every hand of every frame, lifted to the camera frame (no tracking yet): the whole
        frame's (video mode if `video_mode`) and, with `crop_tiles`, the crops' (image mode),
        one detection per hand.

        The landmarker runs on one core, so image-mode work (crops; whole frames too without
        video mode) is shared by `workers` landmarkers in threads, each frame's in the frame's
        order; the detections are the same as one landmarker's (image mode keeps no state).
        """
        W, H = clip.size
        K = np.asarray(clip.K, dtype=np.float64)
        frames = [np.asarray(f) for f in clip.rgb]
        found = self._detect_frames(frames, list(range(len(frames))), W, H, K, clip.fps)
        if not self.mirror_pass:
            return found
        # the frames with a hand once more, mirrored left to right (K's cx mirrored with them):
        # each hand found there, mirrored back, is kept with the same hand's detection
        todo = [t for t, dets in enumerate(found) if dets]
        K_mirror = K.copy()
        K_mirror[0, 2] = W - 1 - K[0, 2]
        mirrored = self._detect_frames([np.ascontiguousarray(frames[t][:, ::-1]) for t in todo], todo, W, H, K_mirror, clip.fps)
        for t, more in zip(todo, mirrored):
            more = [mirrored_back(m, W) for m in more]
            for d in found[t]:
                same = [m for m in more if same_hand(d, m)]
                d.mirror = max(same, key=lambda m: m.score) if same else None
        return found

    def _detect_frames(self, frames: list[np.ndarray], ids: list[int], W: int, H: int, K: np.ndarray,
                       fps: float) -> list[list[Detection]]:
        """`detect` on `frames` (numbered `ids`, increasing, for the detections and video mode's
        time stamps) with intrinsics K."""
        import queue
        from concurrent.futures import ThreadPoolExecutor

        boxes = crop_boxes(W, H, self.crop_tiles)
        # video mode's whole-frame pass stays in this thread, in order, and the crops go to the
        # pool's threads (several crops a frame against one whole frame); without video mode all
        # of it goes to the pool
        threads = self.workers if self.workers > 1 and len(frames) > 1 and (boxes or not self.video_mode) else 0
        made: list = []
        idle: queue.SimpleQueue = queue.SimpleQueue()  # the image-mode landmarkers not in use
        try:
            # every landmarker is made here, one after another: made in several threads at once,
            # their native start-up lines (several writes each) interleave and escape the filter
            with native_logs_hidden():
                main = self._landmarker()
                made.append(main)
                image = [main] if not self.video_mode else []
                for _ in range(max(threads, 1 if boxes else 0) - len(image)):
                    image.append(self._landmarker(video_mode=False) if self.video_mode else self._landmarker())
                    made.append(image[-1])
            for landmarker in image:
                idle.put(landmarker)

            def crops(t: int, dets: list[Detection]) -> list[Detection]:
                if self.crop_one_per_hand:
                    # with num_hands > 1 the landmarker can return one hand twice (two fits, boxes
                    # overlapping): kept, the copy became a second track of the "other" hand
                    dets = merge_duplicates([], dets)
                upright = [d for d in dets if finger_angle_deg(d.uv) <= self.max_finger_angle_deg]
                if not boxes or not (self.crop_when == "always" or not upright):
                    return dets
                cropper = idle.get()
                try:
                    more = [d for box in boxes for d in self._detect_in(cropper, frames[t], box, ids[t], None, K)
                            if not (self.crop_one_per_hand and cut_by_crop(d.uv, box, W, H))]
                finally:
                    idle.put(cropper)
                return merge_duplicates(dets, more) if self.crop_one_per_hand else dets + more

            def image_frame(t: int) -> list[Detection]:
                landmarker = idle.get()
                try:
                    dets = self._detect_in(landmarker, frames[t], (0, 0, W, H), ids[t], None, K)
                finally:
                    idle.put(landmarker)
                return crops(t, dets)

            if not self.video_mode:
                return thread_map(image_frame, range(len(frames)), max(threads, 1))
            with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="embodiswap-hands") if threads else nullcontext() as pool:
                pending = []
                for t, frame in enumerate(frames):
                    stamp_ms = int(round(ids[t] * 1000.0 / max(fps, 1e-3)))
                    dets = self._detect_in(main, frame, (0, 0, W, H), ids[t], stamp_ms, K)
                    pending.append(pool.submit(crops, t, dets) if pool else crops(t, dets))
                return [p.result() if pool else p for p in pending]
        finally:
            with native_logs_hidden():
                for landmarker in made:
                    landmarker.close()

    def _detect_in(self, landmarker, frame: np.ndarray, box: tuple[int, int, int, int], t: int,
                   stamp_ms: int | None, K: np.ndarray) -> list[Detection]:
        """The landmarker's hands in the crop `box` (x0, y0, x1, y1; the whole frame or a part) of
        frame t (video mode at `stamp_ms`, image mode for None), in the whole frame's pixels, lifted
        with the whole frame's K (the same as the crop's K with its principal point shifted by the
        crop's offset)."""
        import mediapipe as mp

        x0, y0, x1, y1 = box
        part = frame[y0:y1, x0:x1]
        scale = min(1.0, self.max_side_px / max(x1 - x0, y1 - y0))
        if scale < 1.0:
            part = cv2.resize(part, (round((x1 - x0) * scale), round((y1 - y0) * scale)), interpolation=cv2.INTER_AREA)
        image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(part))
        # every frame: the palm model warns on the first frame, the landmark model on the first
        # frame with a palm, and LiteRT on the first input it finds misaligned (any frame)
        with native_logs_hidden():
            result = landmarker.detect(image) if stamp_ms is None else landmarker.detect_for_video(image, stamp_ms)
        W = frame.shape[1]
        dets = []
        for lms, world, label in zip(result.hand_landmarks, result.hand_world_landmarks, result.handedness):
            # normalised image coordinates -> pixels with centres at integers (K's convention)
            uv = np.array([[p.x * (x1 - x0) - 0.5 + x0, p.y * (y1 - y0) - 0.5 + y0] for p in lms], dtype=np.float64)
            world_m = np.array([[p.x, p.y, p.z] for p in world], dtype=np.float64)
            lift = lift_to_camera(uv, world_m, K, refine_rotation=self.refine_rotation)
            if not np.isfinite(lift.reprojection_px):
                continue
            hand_px = np.linalg.norm(uv[MIDDLE_MCP] - uv[WRIST]) + 1e-6
            fit = 1.0 / (1.0 + (lift.reprojection_px / (0.25 * hand_px)) ** 2)
            score = float(label[0].score) if label else 1.0
            dets.append(Detection(t, uv, lift.keypoints_3d, score * fit, chirality(world_m), side_cue(uv, W),
                                  dorsal_cue(uv), world_m))
        return dets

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
            max_finger_angle_deg=self.max_finger_angle_deg,
            depth_smooth_sigma_frames=self.depth_smooth_sigma_frames,
            depth_median_frames=self.depth_median_frames,
        )


WEAK_HANDEDNESS = 0.3
"""A track's `handedness_score` nearer zero than this is weak evidence: where the acting hand is
known and no track was labelled it, the longest such track is taken for it (a right fist seen from
behind in the middle of the image, side cue +0.14, back-of-hand cue -0.69: score -0.06)."""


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
    max_finger_angle_deg: float = 180.0,
    depth_smooth_sigma_frames: float = 3.0,
    depth_median_frames: int = 7,
) -> HandTrack:
    """Turn per-frame detections into the dominant hand's track (see `MediaPipeHands`).

    With `fix_chirality`, a detection whose metric shape is of the other hand than its track's
    label is replaced by the mirrored frame's fit or lifted again with the mirrored shape
    (`lifting.agree_chirality`): the detector's own left/right is often wrong, and with it the
    depth order of the keypoints. With
    `orientation_flip_deg`, the dominant hand's frames whose hand orientation jumps away from
    the clip's main run by more than that are marked invalid (`lifting.consistent_orientation`).
    The dominant hand's distance is smoothed along the track (`lifting.smooth_hand_depth`).
    Tracks whose median `finger_angle_deg` exceeds `max_finger_angle_deg` are not the wearer's
    hands and are dropped. Where `hand` is given and no track was labelled it, the longest track
    is taken for it if its cues were weak (`WEAK_HANDEDNESS`).
    """
    T = num_frames
    rate = fps / REFERENCE_FPS  # the frame counts below are at 30 fps: the same time at any rate
    tracks = associate(per_frame, width, max_gap=frames_at(5, rate), rate=rate)
    keep = min(frames_at(min_track_frames, rate), T)
    tracks = [tr for tr in tracks if len(tr.detections) >= keep
              and np.median([finger_angle_deg(d.uv) for d in tr.detections]) <= max_finger_angle_deg]
    labels = label_tracks(tracks)
    if hand in HANDS and tracks and hand not in labels:
        # the acting hand is known (the source says, or the user) and no track was labelled it:
        # the longest track is taken for it where the cues that labelled it were weak
        longest = max(range(len(tracks)), key=lambda i: len(tracks[i].detections))
        if abs(tracks[longest].handedness_score()) < WEAK_HANDEDNESS:
            labels[longest] = hand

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
            valid &= consistent_orientation(R, valid, orientation_flip_deg, rate=rate)
        uv, z, conf, valid = fill_gaps(uv, z, conf, valid, frames_at(fill_gap_frames, rate) if fill_gap_frames else 0)
        if depth_smooth_sigma_frames > 0 or depth_median_frames > 1:
            median = frames_at(depth_median_frames, rate) | 1 if depth_median_frames > 1 else depth_median_frames
            z = smooth_hand_depth(z, valid, depth_smooth_sigma_frames * rate, median)
        if smooth_sigma_frames > 0:
            uv = smooth_valid(uv, valid, smooth_sigma_frames * rate)
            z = smooth_valid(z, valid, smooth_sigma_frames * rate)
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
