"""Per-clip scale consistency for monocular metric depth (shared by the depth adapters).

A monocular network's metric scale drifts from frame to frame (flicker) and follows the focal
length it was trained with, not the one of the video. Two corrections, both pure functions:
- `focal_scale`: a fixed factor per clip from K. A network trained on cameras with focal
  f_train (as a fraction of the image width) that sees a video with focal f sees objects
  f / f_train times larger than it expects at the same distance, so it answers a depth that
  many times too small: multiply by (fx / W) / f_train.
- `stabilise_scale`: each frame's median depth is pulled onto a running median of the clip's
  per-frame medians, which removes one-frame scale jumps but keeps slow true changes (the
  camera moving closer to the table).
"""

from __future__ import annotations

import numpy as np


def focal_scale(K: np.ndarray, width_px: int, train_focal_ratio: float | None) -> float:
    """The factor that maps a network's depth to the video's focal length.

    Args:
        K: (3, 3) intrinsics of the video, pixels.
        width_px: the image width K belongs to.
        train_focal_ratio: the training camera's fx / width; None for no correction
            (networks that take K themselves).
    """
    if train_focal_ratio is None:
        return 1.0
    if train_focal_ratio <= 0:
        raise ValueError(f"train_focal_ratio must be > 0, not {train_focal_ratio}")
    return float(K[0, 0]) / float(width_px) / float(train_focal_ratio)


def stabilise_scale(depth_m: np.ndarray, window_frames: int) -> np.ndarray:
    """(T, H, W) depth with each frame rescaled so its median follows the clip's running median.

    Args:
        depth_m: (T, H, W) float32 metres (non-finite or non-positive pixels are ignored).
        window_frames: the running median's length in frames (odd); 1 returns the input.
    """
    T = depth_m.shape[0]
    if window_frames <= 1 or T < 2:
        return depth_m
    med = np.empty(T, np.float64)
    for t in range(T):
        d = depth_m[t]
        ok = np.isfinite(d) & (d > 0)
        med[t] = np.median(d[ok]) if ok.any() else np.nan
    if not np.isfinite(med).any():
        return depth_m
    log_m = np.log(np.where(np.isfinite(med), med, np.nanmedian(med)))
    half = window_frames // 2
    padded = np.pad(log_m, half, mode="edge")
    target = np.array([np.median(padded[t : t + 2 * half + 1]) for t in range(T)])
    scale = np.exp(target - log_m).astype(np.float32)
    return depth_m * scale[:, None, None]
