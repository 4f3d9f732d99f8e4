"""Tiny clips for the storage tests, made in memory."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.storage.dataset import ClipAttrs

W, H, T = 64, 48, 6


def clip_attrs(num_frames: int = T, action: str = "open", **extra) -> ClipAttrs:
    """A valid `ClipAttrs` for a W x H clip of ``num_frames`` frames."""
    K = [[50.0, 0.0, W / 2], [0.0, 50.0, H / 2], [0.0, 0.0, 1.0]]
    return ClipAttrs(
        source="test", action=action, hand="right", fps=30.0, K=K, size=(W, H), num_frames=num_frames, extra=extra
    )


def smooth_rgb(num_frames: int = T, seed: int = 0) -> np.ndarray:
    """(T, H, W, 3) uint8 frames of moving gradients and a disc: image-like, compressible."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    frames = []
    for t in range(num_frames):
        cx, cy = W * (0.3 + 0.05 * t), H * 0.5
        disc = ((x - cx) ** 2 + (y - cy) ** 2 < (H / 5) ** 2)[..., None]
        base = np.stack([x / W * 200, y / H * 180, 90 + 0 * x], -1) + rng.normal(0, 1.5, (H, W, 3))
        frames.append(np.where(disc, [200, 60, 40], base))
    return np.clip(frames, 0, 255).astype(np.uint8)


def clip_arrays(num_frames: int = T, seed: int = 0) -> dict[str, np.ndarray]:
    """One array of each kind, with the shapes and dtypes of storage/schema.py."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.3, 2.0, (num_frames, H, W)).astype(np.float32)
    pose = np.tile(np.eye(4), (num_frames, 1, 1))
    pose[:, :3, 3] = rng.normal(size=(num_frames, 3))
    return {
        "source/rgb": smooth_rgb(num_frames, seed),
        "annotations/mask": depth < 1.0,
        "annotations/keypoints_2d": rng.uniform(0, W, (num_frames, 21, 2)).astype(np.float32),
        "annotations/hand_valid": np.arange(num_frames) % 3 != 0,
        "annotations/camera_pose": pose,
        "annotations/depth": depth,
        "annotations/target_point": np.array([0.1, -0.2, 0.8]),
        "ik/joints": rng.normal(size=(num_frames, 7)),
    }


@pytest.fixture
def make_attrs():
    """`clip_attrs`, the factory of valid clip attributes."""
    return clip_attrs


@pytest.fixture
def make_arrays():
    """`clip_arrays`, the factory of one array of each kind."""
    return clip_arrays


@pytest.fixture
def make_rgb():
    """`smooth_rgb`, the factory of image-like frames."""
    return smooth_rgb
