"""Hand keypoints to a gripper pose and aperture (the paper's section 3), plus optional smoothing.

Keypoints are the 21 MANO/OpenPose points kp0..kp20 (0 wrist; 1-4 thumb; 5-8 index; 9-12
middle; 13-16 ring; 17-20 pinky, knuckle to tip), metres, in the camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from embodiswap.robots.geometry import palm_cross, slerp_rotation


@dataclass(frozen=True)
class RetargetResult:
    """Hand poses and apertures for a clip.

    Attributes:
        T_camera_hand: (T, 4, 4) float64 hand frame in the camera frame; NaN where not valid.
        aperture_m: (T,) float32 thumb-tip to index-tip distance, clamped to the gripper range; NaN where not valid.
        valid: (T,) bool, input valid and the palm not degenerate.
    """

    T_camera_hand: np.ndarray
    aperture_m: np.ndarray
    valid: np.ndarray


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0), n[..., 0]


def hand_frame(keypoints_3d: np.ndarray, hand: Literal["left", "right"]) -> tuple[np.ndarray, np.ndarray]:
    """The paper's hand frame from 21 keypoints, made an exact rotation.

    With kp_i the keypoints (metres, camera frame):

        G_c = (kp1 + kp5 + kp9 + kp13 + kp17) / 5                 (palm centre: translation)
        n   = (kp5 - kp0) x (kp17 - kp0)                           (palm normal, paper's G_z)
        a   = (kp5 + kp9 + kp13 + kp17) / 4 - kp1                  (thumb base to finger bases, paper's G_x)
        z   = s * n / |n|,  s = +1 (right hand), -1 (left hand)
        x   = (a - (a.z) z) / |a - (a.z) z|                        (Gram-Schmidt: the palm normal is kept)
        y   = z x x
        T_camera_hand = [[x y z G_c], [0 0 0 1]]

    For a right hand this is exactly the paper's T_g (y = G_z x G_x). For a left hand the paper's
    y = -(G_z x G_x) with z = G_z would make a reflection (det -1), because the cross product
    of mirrored vectors flips; we keep the paper's x and y and flip z instead, so z is the same
    anatomical palm normal (out of the palm) on both hands and T is a rotation.

    Args:
        keypoints_3d: (..., 21, 3) keypoints, metres.
        hand: "left" or "right".

    Returns:
        T (..., 4, 4) float64 and ok (...) bool (False where the palm is degenerate: collinear
        points or the thumb axis along the palm normal).
    """
    if hand not in ("left", "right"):
        raise ValueError(f"hand must be 'left' or 'right', got {hand!r}")
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    if kp.shape[-2:] != (21, 3):
        raise ValueError(f"keypoints must have shape (..., 21, 3), got {kp.shape}")
    c = kp[..., [1, 5, 9, 13, 17], :].mean(axis=-2)
    n = palm_cross(kp)
    a = kp[..., [5, 9, 13, 17], :].mean(axis=-2) - kp[..., 1, :]
    z, nn = _unit(n)
    if hand == "left":
        z = -z
    x, xn = _unit(a - np.sum(a * z, axis=-1, keepdims=True) * z)
    y = np.cross(z, x)
    T = np.zeros(kp.shape[:-2] + (4, 4))
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3] = x, y, z, c
    T[..., 3, 3] = 1.0
    ok = (nn > 1e-8) & (xn > 1e-4) & np.all(np.isfinite(kp), axis=(-1, -2))
    return T, ok


def aperture(keypoints_3d: np.ndarray, range_m: tuple[float, float] | None = None) -> np.ndarray:
    """Thumb-tip (kp4) to index-tip (kp8) distance (...), metres, clamped to `range_m` if given."""
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    d = np.linalg.norm(kp[..., 4, :] - kp[..., 8, :], axis=-1)
    if range_m is not None:
        d = np.clip(d, range_m[0], range_m[1])
    return d


class SmoothingSettings(BaseModel):
    """Temporal smoothing of hand poses; off by default (the paper does not smooth).

    Measured on a synthetic 4 s clip at 30 fps (true poses known, 4 mm keypoint noise; see
    tests/robots/test_retarget.py), mean position / orientation error: raw 3.0 mm / 6.8 deg;
    slerp (alpha 0.3) 1.5 mm / 2.0 deg; one_euro (defaults) 2.7 mm / 5.1 deg. The causal filter
    lags on motion, so on offline clips prefer slerp.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    method: Literal["none", "slerp", "one_euro"] = "none"
    """none; slerp: zero-lag forward-backward exponential smoothing (position lerp, rotation SLERP), for offline clips;
    one_euro: the causal one-euro filter (Casiez et al. 2012) on position, SLERP with the same adaptive rate on rotation."""
    alpha: float = 0.3
    """slerp: weight of the new frame per step (1 = no smoothing)."""
    min_cutoff_hz: float = 4.0
    """one_euro: cutoff at rest; lower removes more jitter."""
    beta: float = 50.0
    """one_euro: how fast the cutoff rises with speed (s/m); higher lags less on fast motion."""
    d_cutoff_hz: float = 1.0
    """one_euro: cutoff of the speed estimate."""


def _ema(T: np.ndarray, alphas: np.ndarray) -> np.ndarray:
    out = T.copy()
    for t in range(1, len(T)):
        a = alphas[t]
        out[t, :3, 3] = out[t - 1, :3, 3] + a * (T[t, :3, 3] - out[t - 1, :3, 3])
        out[t, :3, :3] = slerp_rotation(out[t - 1, :3, :3], T[t, :3, :3], a)
    return out


def smooth_poses(T_camera_hand: np.ndarray, valid: np.ndarray, settings: SmoothingSettings, fps: float = 30.0) -> np.ndarray:
    """Smooth a pose trajectory (T, 4, 4) over each run of consecutive valid frames.

    Invalid frames stay as they are and split the runs (no smoothing across gaps).
    """
    T = np.array(T_camera_hand, dtype=np.float64, copy=True)
    if settings.method == "none":
        return T
    valid = np.asarray(valid, dtype=bool)
    idx = np.flatnonzero(valid)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if len(idx) else []
    for run in runs:
        if len(run) < 2:
            continue
        seg = T[run]
        if settings.method == "slerp":
            a = np.full(len(seg), settings.alpha)
            fwd = _ema(seg, a)
            bwd = _ema(fwd[::-1], a)[::-1]
            T[run] = bwd
        else:
            dt = 1.0 / fps
            pos = seg[:, :3, 3]

            def alpha(cut):
                tau = 1.0 / (2 * np.pi * cut)
                return 1.0 / (1.0 + tau / dt)

            speed = np.zeros(len(seg))
            ds = 0.0
            for t in range(1, len(seg)):
                raw = np.linalg.norm(pos[t] - pos[t - 1]) / dt
                ds = ds + alpha(settings.d_cutoff_hz) * (raw - ds)
                speed[t] = ds
            a = alpha(settings.min_cutoff_hz + settings.beta * speed)
            T[run] = _ema(seg, a)
    return T


def retarget_hand(
    keypoints_3d: np.ndarray,
    hand: Literal["left", "right"],
    valid: np.ndarray | None = None,
    aperture_range_m: tuple[float, float] | None = None,
    smoothing: SmoothingSettings | None = None,
    fps: float = 30.0,
) -> RetargetResult:
    """Hand poses and gripper apertures for a clip.

    Args:
        keypoints_3d: (T, 21, 3) keypoints, metres, camera frame.
        hand: "left" or "right" (the hand that acts).
        valid: (T,) bool, frames with a detected hand (default all).
        aperture_range_m: (min, max) gripper opening to clamp to (`robot.gripper.aperture_range_m`).
        smoothing: optional temporal smoothing (default none).
        fps: frame rate, for the one-euro filter.

    Returns:
        RetargetResult: T_camera_hand (T, 4, 4), aperture_m (T,), valid (T,).
    """
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    T, ok = hand_frame(kp, hand)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(ok.shape)
    ap = aperture(kp, aperture_range_m)
    if smoothing is not None and smoothing.method != "none":
        T = smooth_poses(T, ok, smoothing, fps)
    T[~ok] = np.nan
    ap = np.where(ok, ap, np.nan).astype(np.float32)
    return RetargetResult(T_camera_hand=T, aperture_m=ap, valid=ok)
