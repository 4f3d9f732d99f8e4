"""Tiny clips for the adapter contract tests: a skin-coloured hand blob on a table, with keypoints."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.models.protocols import ClipFrames, HandTrack


def make_clip(T: int = 2, W: int = 64, H: int = 48, seed: int = 0) -> tuple[ClipFrames, HandTrack]:
    """A T-frame clip with a hand-like blob moving right, and its 21 keypoints on the blob."""
    rng = np.random.default_rng(seed)
    rgb = np.empty((T, H, W, 3), np.uint8)
    rgb[:] = (90, 110, 140)
    rgb = np.clip(rgb + rng.integers(-8, 9, rgb.shape), 0, 255).astype(np.uint8)
    uv = np.zeros((T, 21, 2), np.float32)
    for t in range(T):
        cx, cy = 0.4 * W + 2 * t, 0.5 * H
        yy, xx = np.mgrid[:H, :W]
        blob = ((xx - cx) / (0.15 * W)) ** 2 + ((yy - cy) / (0.2 * H)) ** 2 < 1
        rgb[t][blob] = (200, 150, 120)
        # wrist below, fingers fanning upwards
        uv[t, 0] = (cx, cy + 0.18 * H)
        for f in range(5):
            for j in range(4):
                uv[t, 1 + 4 * f + j] = (cx + (f - 2) * 0.05 * W, cy + 0.08 * H - j * 0.06 * H)
    z = 0.5 + 0.01 * np.arange(21, dtype=np.float32)
    fx = 0.9 * W
    K = np.array([[fx, 0, W / 2], [0, fx, H / 2], [0, 0, 1]], np.float64)
    xyz = np.concatenate([(uv - K[:2, 2]) / fx * z[None, :, None], np.broadcast_to(z[None, :, None], (T, 21, 1))], axis=2)
    clip = ClipFrames(clip_id="tiny", rgb=rgb, K=K, fps=30.0, hand="right")
    hands = HandTrack(
        keypoints_2d=uv, keypoints_3d=xyz.astype(np.float32), valid=np.ones(T, bool),
        camera_pose=np.tile(np.eye(4), (T, 1, 1)), hand="right", confidence=np.ones(T, np.float32),
    )  # fmt: skip
    return clip, hands


@pytest.fixture
def tiny_clip():
    return make_clip()


@pytest.fixture
def clip_factory():
    return make_clip
