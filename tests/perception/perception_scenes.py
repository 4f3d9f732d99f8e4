"""Small drawn test scenes for the perception backends (made in memory, seeded)."""

from __future__ import annotations

import cv2
import numpy as np


def textured_background(height: int, width: int, seed: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 static texture with structure at several scales (ORB finds corners)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.float32)
    for cell in (64, 16, 4):
        small = rng.uniform(0, 255, (height // cell + 2, width // cell + 2, 3)).astype(np.float32)
        img += cv2.resize(small, (width + 2 * cell, height + 2 * cell), interpolation=cv2.INTER_CUBIC)[cell:cell + height, cell:cell + width] / 3
    for _ in range(60):
        x, y = rng.integers(0, width), rng.integers(0, height)
        color = tuple(float(c) for c in rng.uniform(0, 255, 3))
        cv2.rectangle(img, (int(x), int(y)), (int(x + rng.integers(5, 40)), int(y + rng.integers(5, 40))), color, -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def moving_blob_clip(
    frames: int = 12, height: int = 120, width: int = 160, pan_px: float = 1.5, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A skin-coloured disc crossing a static texture while the camera pans.

    Returns:
        rgb: (T, H, W, 3) uint8 frames with the disc.
        mask: (T, H, W) bool, the disc.
        background: (T, H, W, 3) uint8 the same frames without the disc (ground truth).
    """
    margin = int(np.ceil(pan_px * frames)) + 2
    world = textured_background(height + 2 * margin, width + 2 * margin, seed)
    rgb, mask, bg = [], [], []
    radius = height // 5
    for t in range(frames):
        ox = margin + int(round(pan_px * (t - frames / 2)))
        oy = margin + int(round(0.5 * pan_px * (t - frames / 2)))
        frame_bg = world[oy:oy + height, ox:ox + width].copy()
        centre = (int(radius + (width - 2 * radius) * t / max(frames - 1, 1)), height // 2)
        m = np.zeros((height, width), np.uint8)
        cv2.circle(m, centre, radius, 1, -1)
        frame = frame_bg.copy()
        frame[m > 0] = (224, 172, 140)
        rgb.append(frame)
        mask.append(m > 0)
        bg.append(frame_bg)
    return np.stack(rgb), np.stack(mask), np.stack(bg)


def psnr(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> float:
    """PSNR in dB between uint8 images over the pixels `where`."""
    d = a[where].astype(np.float64) - b[where].astype(np.float64)
    mse = max(float((d**2).mean()), 1e-10)
    return 10.0 * np.log10(255.0**2 / mse)
