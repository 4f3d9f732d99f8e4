"""Embedded CPU perception backends on synthetic ground truth (`make bench`).

Clips from the synthetic source (`generate_clip`, 640x480) with exact annotations; each stage
is measured on its own inputs where the chain would mix errors, and on the real chain too:

- hands "mediapipe" (hand="auto", the clip's hand not given): detection rate over the frames
  where the hand is in view, 2D keypoint error (all 21 keypoints, and the visible ones), 3D
  error in the camera frame and wrist-aligned, the dominant hand's side, and the error of the
  palm centre's motion over `MOTION_FRAMES` frames (what a relative-pose label measures).
  Baseline: the raw detector (best detection per frame, no tracking, smoothing or gap
  filling); for the motion also the tracking without the depth smoothing (keypoint sigma 1).
  With "measured depth": the tracked hand moved to its palm's depth in the source's true depth
  map (with the actor), as retarget does where a depth backend measures the frames as seen
  (`retarget.hand_depth`); baseline: the detector's own distance. With "+ palm tilt" that hand
  also tilted to the depths measured on its wrist and knuckles (`retarget.palm_tilt`): the error
  of the hand frame's orientation (`retarget.hand_frame`); baseline: measured depth alone.
- segment "grabcut": mask IoU seeded by the true keypoints and by MediaPipe's. Baseline: the
  seed region alone (hull, bones and forearm band, without GrabCut).
- inpaint "temporal" against "opencv" (the baseline): PSNR inside the true mask against the
  true hand-free background, given the true mask.
- depth "hand-anchored": median absolute error of the scene depth; "none" has no depth.

ms/frame is wall time per frame, best of one run on a shared machine (noisy, up to 2x).
Set EMBODISWAP_BENCH_PERCEPTION_ACTIONS (default all five), _FRAMES (24), _LEFT (actions also
run left-handed, default "open,pour") to shrink or grow it.
"""

from __future__ import annotations

import os
import time

import numpy as np

from cv2 import GC_FGD, GC_PR_FGD

from embodiswap.models.hands.lifting import REFERENCE_FPS, depth_at_keypoints, frames_at, scale_to_measured_depth, tilt_to_measured_depth
from embodiswap.models.hands.mediapipe import DEFAULT_MODEL_PATH, MediaPipeHands, track_hands
from embodiswap.models.protocols import ClipFrames, HandTrack
from embodiswap.models.registry import load_backend
from embodiswap.models.segmentation.grabcut import GrabCutMask
from embodiswap.robots.geometry import geodesic_deg
from embodiswap.robots.retarget import hand_frame
from embodiswap.storage.sources.synthetic import SynthSettings, generate_clip

ACTIONS = os.environ.get("EMBODISWAP_BENCH_PERCEPTION_ACTIONS", "open,close,pour,cut,place").split(",")
LEFT = [a for a in os.environ.get("EMBODISWAP_BENCH_PERCEPTION_LEFT", "open,pour").split(",") if a]
FRAMES = int(os.environ.get("EMBODISWAP_BENCH_PERCEPTION_FRAMES", 24))
SIZE = "640x480"
MOTION_FRAMES = 6
PALM = [0, 5, 9, 13, 17]


def motion_errors_mm(xyz: np.ndarray, valid: np.ndarray, true_xyz: np.ndarray, true_valid: np.ndarray, k: int = MOTION_FRAMES) -> np.ndarray:
    """|estimated - true| palm-centre displacement from t to t+k (mm) where all four are valid."""
    p, q = xyz[:, PALM].mean(1), true_xyz[:, PALM].mean(1)
    ok = valid[:-k] & valid[k:] & true_valid[:-k] & true_valid[k:]
    return 1000 * np.linalg.norm((p[k:] - p[:-k]) - (q[k:] - q[:-k]), axis=-1)[ok]


def psnr(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> float:
    d = a[where].astype(np.float64) - b[where].astype(np.float64)
    return float(10 * np.log10(255.0**2 / max((d**2).mean(), 1e-10)))


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def truth_track(c) -> HandTrack:
    v = c.hand_valid
    return HandTrack(c.keypoints_2d, c.keypoints_3d, v, c.T_world_camera, c.hand, v.astype(np.float32))


def raw_track(per_frame, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The detector alone: its best detection per frame."""
    uv, xyz, valid = np.zeros((T, 21, 2)), np.zeros((T, 21, 3)), np.zeros(T, bool)
    for t, dets in enumerate(per_frame):
        if dets:
            d = max(dets, key=lambda d: d.score)
            uv[t], xyz[t], valid[t] = d.uv, d.xyz, True
    return uv, xyz, valid


class Totals:
    def __init__(self) -> None:
        self.v: dict[str, list] = {}

    def add(self, key: str, values) -> None:
        self.v.setdefault(key, []).extend(np.atleast_1d(np.asarray(values, dtype=np.float64)).tolist())

    def median(self, key: str) -> float:
        return float(np.median(self.v[key])) if self.v.get(key) else float("nan")

    def mean(self, key: str) -> float:
        return float(np.mean(self.v[key])) if self.v.get(key) else float("nan")

    def total(self, key: str) -> float:
        return float(np.sum(self.v.get(key, [])))


def test_bench_perception_on_synthetic_ground_truth():
    assert DEFAULT_MODEL_PATH.is_file(), f"{DEFAULT_MODEL_PATH} missing: run `make mediapipe-model`"
    clips = [(a, "right") for a in ACTIONS] + [(a, "left") for a in LEFT]
    tot = Totals()
    hands_backend = MediaPipeHands()
    grabcut = GrabCutMask()
    temporal, opencv = load_backend("inpaint", "temporal"), load_backend("inpaint", "opencv")
    anchored = load_backend("depth", "hand-anchored")
    print(f"\nperception on synthetic clips: {len(clips)} clips x {FRAMES} frames at {SIZE}")
    print(f"{'clip':>12} {'in view':>7} {'det':>5} {'px':>6} {'mm':>6} {'side':>5} {'IoU gt-kp':>9} {'IoU mp-kp':>9} {'PSNR tmp':>8} {'PSNR cv':>8}")
    for action, hand in clips:
        t0 = time.perf_counter()
        c = generate_clip(action, 0, SynthSettings(actions=[action], frames=FRAMES, size=SIZE, hand=hand, seed=0))
        tot.add("gen_s", time.perf_counter() - t0)
        T = c.num_frames
        clip = ClipFrames(c.clip_id, c.rgb, c.K, c.fps, hand=None)  # the side is to be found
        gv = c.hand_valid
        tot.add("frames", T)

        t0 = time.perf_counter()
        per_frame = hands_backend.detect(clip)
        t_detect = time.perf_counter() - t0
        t0 = time.perf_counter()
        track = track_hands(per_frame, num_frames=T, width=c.size[0], K=c.K, fps=c.fps)
        tot.add("hands_ms", 1000 * (t_detect + time.perf_counter() - t0) / T)
        raw_uv, raw_xyz, raw_valid = raw_track(per_frame, T)
        plain = track_hands(per_frame, num_frames=T, width=c.size[0], K=c.K, fps=c.fps, smooth_sigma_frames=1.0,
                            depth_smooth_sigma_frames=0.0, depth_median_frames=1)
        tot.add("motion_mm", motion_errors_mm(track.keypoints_3d, track.valid, c.keypoints_3d, gv))
        tot.add("motion_mm_plain", motion_errors_mm(plain.keypoints_3d, plain.valid, c.keypoints_3d, gv))
        tot.add("motion_mm_raw", motion_errors_mm(raw_xyz, raw_valid, c.keypoints_3d, gv))
        # what retarget does where a depth backend measures the frames as seen (retarget.hand_depth):
        # the hand moved along its rays to its palm's depth in the map, here the source's true depth
        rate = c.fps / REFERENCE_FPS
        at_hand = depth_at_keypoints(c.depth_m, track.keypoints_2d, track.valid)
        measured_xyz, _ = scale_to_measured_depth(track.keypoints_3d, track.valid, at_hand,
                                                  sigma_frames=3.0 * rate, median_frames=frames_at(7, rate) | 1)
        tot.add("motion_mm_measured", motion_errors_mm(measured_xyz, track.valid, c.keypoints_3d, gv))
        # and the palm tilted to the depths measured on it (retarget.palm_tilt)
        tilted_xyz, _ = tilt_to_measured_depth(measured_xyz, track.valid, at_hand, c.K)
        ok = track.valid & gv
        if ok.any():
            R_true = hand_frame(c.keypoints_3d[ok], hand)[0][:, :3, :3]
            for key, xyz in (("deg_measured", measured_xyz), ("deg_tilted", tilted_xyz)):
                tot.add(key, geodesic_deg(hand_frame(xyz[ok], hand)[0][:, :3, :3], R_true))

        both = track.valid & gv
        e2 = np.linalg.norm(track.keypoints_2d[both] - c.keypoints_2d[both], axis=-1)
        vis = c.keypoint_visible[both]
        e3 = np.linalg.norm(track.keypoints_3d[both] - c.keypoints_3d[both], axis=-1)
        rel = np.linalg.norm(
            (track.keypoints_3d[both] - track.keypoints_3d[both][:, :1]) - (c.keypoints_3d[both] - c.keypoints_3d[both][:, :1]), axis=-1
        )
        tot.add("in_view", gv.sum())
        tot.add("det", (track.valid & gv).sum())
        tot.add("false_det", (track.valid & ~gv).sum())
        tot.add("px", e2.ravel())
        tot.add("px_vis", e2[vis])
        tot.add("mm", 1000 * e3.ravel())
        tot.add("mm_measured", 1000 * np.linalg.norm(measured_xyz[both] - c.keypoints_3d[both], axis=-1).ravel())
        tot.add("mm_rel", 1000 * rel.ravel())
        tot.add("side_ok", float(track.hand == hand))
        rb = raw_valid & gv
        tot.add("raw_det", rb.sum())
        tot.add("raw_px", np.linalg.norm(raw_uv[rb] - c.keypoints_2d[rb], axis=-1).ravel())
        tot.add("raw_mm", 1000 * np.linalg.norm(raw_xyz[rb] - c.keypoints_3d[rb], axis=-1).ravel())

        t0 = time.perf_counter()
        m_gt = grabcut(clip, truth_track(c))
        tot.add("seg_ms", 1000 * (time.perf_counter() - t0) / T)
        m_mp = grabcut(clip, track)
        ious_gt = [iou(m_gt[t], c.mask[t]) for t in np.flatnonzero(gv)]
        ious_mp = [iou(m_mp[t], c.mask[t]) for t in np.flatnonzero(gv)]
        tot.add("iou_gt", ious_gt)
        tot.add("iou_mp", ious_mp)
        seeds_iou = []
        for t in np.flatnonzero(gv):
            uv = c.keypoints_2d[t].astype(np.float64)
            lab = grabcut.seeds(uv, *c.mask.shape[1:], grabcut.forearm_direction(uv, *c.mask.shape[1:], hand))
            seeds_iou.append(iou(np.isin(lab, (GC_FGD, GC_PR_FGD)), c.mask[t]))
        tot.add("iou_seeds", seeds_iou)

        has = c.mask.any(axis=(1, 2))
        t0 = time.perf_counter()
        out_t = temporal(clip, c.mask)
        tot.add("tmp_ms", 1000 * (time.perf_counter() - t0) / T)
        t0 = time.perf_counter()
        out_o = opencv(clip, c.mask)
        tot.add("cv_ms", 1000 * (time.perf_counter() - t0) / T)
        p_t, p_o = psnr(out_t[has], c.background_rgb[has], c.mask[has]), psnr(out_o[has], c.background_rgb[has], c.mask[has])
        tot.add("psnr_tmp", p_t)
        tot.add("psnr_cv", p_o)

        depth = anchored(clip, truth_track(c)).depth_m
        tot.add("depth_err_m", np.median(np.abs(depth - c.background_depth_m)))

        print(
            f"{c.clip_id[6:18]:>12} {int(gv.sum()):7d} {(track.valid & gv).sum() / max(gv.sum(), 1):5.2f} {np.median(e2) if e2.size else np.nan:6.1f} "
            f"{1000 * np.median(e3) if e3.size else np.nan:6.0f} {track.hand[0]}/{hand[0]} {np.mean(ious_gt):9.3f} {np.mean(ious_mp):9.3f} {p_t:8.2f} {p_o:8.2f}"
        )

    det = tot.total("det") / tot.total("in_view")
    raw_det = tot.total("raw_det") / tot.total("in_view")
    print(f"\n(generation {tot.total('gen_s'):.0f} s, not counted)")
    print("| stage | backend | metric | value | baseline (same run) | ratio |")
    print("|---|---|---|---|---|---|")
    print(f"| hands | mediapipe | detection rate (frames with the hand in view) | {det:.2f} | raw detector {raw_det:.2f} | {det / max(raw_det, 1e-9):.2f}x |")
    print(f"| hands | mediapipe | false detections (frames without the hand) | {int(tot.total('false_det'))} | | |")
    print(f"| hands | mediapipe | 2D keypoint error, median, all 21 (px) | {tot.median('px'):.1f} | raw detector {tot.median('raw_px'):.1f} | {tot.median('px') / tot.median('raw_px'):.2f}x |")
    print(f"| hands | mediapipe | 2D keypoint error, median, visible keypoints (px) | {tot.median('px_vis'):.1f} | | |")
    print(f"| hands | mediapipe | 3D keypoint error, median, camera frame (mm) | {tot.median('mm'):.0f} | raw detector {tot.median('raw_mm'):.0f} | {tot.median('mm') / tot.median('raw_mm'):.2f}x |")
    print(f"| hands | mediapipe | 3D keypoint error, median, wrist-aligned (mm) | {tot.median('mm_rel'):.0f} | | |")
    print(f"| hands | mediapipe + measured depth | 3D keypoint error, median, camera frame, the hand at its palm's depth in the true depth map (mm) | "
          f"{tot.median('mm_measured'):.0f} | the detector's own distance {tot.median('mm'):.0f} | {tot.median('mm_measured') / tot.median('mm'):.2f}x |")
    print(f"| hands | mediapipe + measured depth | palm motion error over {MOTION_FRAMES} frames, median (mm) | {tot.median('motion_mm_measured'):.0f} | "
          f"the detector's own distance {tot.median('motion_mm'):.0f} | {tot.median('motion_mm_measured') / tot.median('motion_mm'):.2f}x |")
    within = {k: float(np.mean(np.asarray(tot.v.get(k, [np.nan])) < 30.0)) for k in ("deg_tilted", "deg_measured")}
    print(f"| hands | mediapipe + measured depth + palm tilt | hand frames within 30 deg of the true orientation, the palm tilted to the true depth map | "
          f"{within['deg_tilted']:.2f} | measured depth alone {within['deg_measured']:.2f} | {within['deg_tilted'] / max(within['deg_measured'], 1e-9):.2f}x |")
    print(f"| hands | mediapipe + measured depth + palm tilt | hand frame orientation error, median (deg; palm/back flips of the detector, near 180, weigh in) | "
          f"{tot.median('deg_tilted'):.1f} | measured depth alone {tot.median('deg_measured'):.1f} | {tot.median('deg_tilted') / tot.median('deg_measured'):.2f}x |")
    print(f"| hands | mediapipe | palm motion error over {MOTION_FRAMES} frames, median (mm) | {tot.median('motion_mm'):.0f} | "
          f"raw detector {tot.median('motion_mm_raw'):.0f}, without depth smoothing {tot.median('motion_mm_plain'):.0f} | "
          f"{tot.median('motion_mm') / tot.median('motion_mm_plain'):.2f}x |")
    print(f"| hands | mediapipe | dominant hand side correct (clips) | {tot.total('side_ok'):.0f}/{len(clips)} | | |")
    print(f"| hands | mediapipe | ms/frame | {tot.mean('hands_ms'):.0f} | | |")
    print(f"| segment | grabcut | mask IoU, true keypoints | {tot.mean('iou_gt'):.3f} | seeds alone {tot.mean('iou_seeds'):.3f} | {tot.mean('iou_gt') / tot.mean('iou_seeds'):.2f}x |")
    print(f"| segment | grabcut | mask IoU, MediaPipe keypoints | {tot.mean('iou_mp'):.3f} | | |")
    print(f"| segment | grabcut | ms/frame | {tot.mean('seg_ms'):.0f} | | |")
    print(f"| inpaint | temporal | PSNR inside the mask (dB) | {tot.mean('psnr_tmp'):.2f} | opencv {tot.mean('psnr_cv'):.2f} | {tot.mean('psnr_tmp') - tot.mean('psnr_cv'):+.2f} dB |")
    print(f"| inpaint | temporal | ms/frame | {tot.mean('tmp_ms'):.0f} | opencv {tot.mean('cv_ms'):.0f} | {tot.mean('tmp_ms') / tot.mean('cv_ms'):.2f}x |")
    print(f"| depth | hand-anchored | scene depth error, median (m) | {tot.median('depth_err_m'):.2f} | | |")
    assert tot.total("in_view") > 0
