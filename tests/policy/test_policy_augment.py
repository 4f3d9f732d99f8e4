"""Random resized crop + flip: the pixels move the way the new intrinsics say; labels mirror on a flip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from embodiswap.models.policy.augment import AugmentSettings, augment
from embodiswap.models.policy.mirror import flip_label, flip_point, flip_pose

H, W = 240, 320
K = np.array([[300.0, 0, 161.0], [0, 300.0, 118.0], [0, 0, 1]])


def marker_frame(point: np.ndarray) -> np.ndarray:
    """A black frame with a white 9x9 square centred where `point` projects."""
    u, v = (K @ point)[:2] / point[2]
    img = np.zeros((H, W, 3), np.uint8)
    ui, vi = int(round(u)), int(round(v))
    img[vi - 4 : vi + 5, ui - 4 : ui + 5] = 255
    return img


def centroid(frame: torch.Tensor) -> np.ndarray:
    w = frame[0].numpy()
    ys, xs = np.mgrid[: w.shape[0], : w.shape[1]]
    return np.array([(w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()])


@pytest.mark.parametrize("seed", range(6))
def test_crop_and_flip_follow_the_intrinsics(seed):
    point = np.array([0.02, -0.01, 0.5])
    rng = np.random.default_rng(seed)
    settings = AugmentSettings(out_size=96, scale=(0.9, 0.99))  # large crops keep the marker inside
    label = np.arange(9, dtype=np.float64)
    proprio = np.eye(4)
    proprio[:3, 3] = [0.1, 0.2, 0.3]
    out = augment(marker_frame(point), K, rng, settings, label=label, proprio=proprio, location=point)
    assert out.frame.shape == (3, 96, 96) and out.frame.dtype == torch.float32
    x0, y0, w, h = out.box
    assert 0.9 * H * W * 0.97 <= w * h <= 0.99 * H * W * 1.03
    # The marker lands where the new K projects the (mirrored, if flipped) point.
    p = flip_point(point) if out.flipped else point
    expected = (out.K @ p)[:2] / p[2]
    np.testing.assert_allclose(centroid(out.frame), expected, atol=0.6)
    if out.flipped:
        np.testing.assert_allclose(out.label, flip_label(label))
        np.testing.assert_allclose(out.proprio, flip_pose(proprio))
        np.testing.assert_allclose(out.location, flip_point(point))
    else:  # cropping changes K only: labels stay as they were
        np.testing.assert_allclose(out.label, label)
        np.testing.assert_allclose(out.proprio, proprio)


def test_flips_happen_at_the_rate_set_and_eval_is_deterministic():
    rng = np.random.default_rng(0)
    frame = np.random.default_rng(1).integers(0, 255, (H, W, 3), dtype=np.uint8)
    flips = [augment(frame, K, rng, AugmentSettings(out_size=32)).flipped for _ in range(200)]
    assert 70 < sum(flips) < 130
    assert not any(augment(frame, K, rng, AugmentSettings(out_size=32, flip_prob=0.0)).flipped for _ in range(20))
    a = augment(frame, K, np.random.default_rng(5), AugmentSettings(out_size=32), train=False)
    b = augment(frame, K, np.random.default_rng(6), AugmentSettings(out_size=32), train=False)
    assert torch.equal(a.frame, b.frame) and a.box == (40, 0, 240, 240) and not a.flipped


def test_crop_areas_cover_the_paper_range():
    from embodiswap.models.policy.augment import sample_crop

    rng = np.random.default_rng(0)
    s = AugmentSettings()
    areas = np.array([np.prod(sample_crop(480, 640, s, rng)[2:]) / (480 * 640) for _ in range(500)])
    assert areas.min() >= 0.39 and areas.max() <= 0.995
    assert areas.min() < 0.45 and areas.max() > 0.93
    # On a 16:9 frame an aspect of at most 4/3 caps the area at 0.75 (as torchvision's crop does).
    wide = np.array([np.prod(sample_crop(1080, 1920, s, rng)[2:]) / (1080 * 1920) for _ in range(200)])
    assert wide.min() >= 0.39 and wide.max() <= 0.75 + 1e-3
