"""Training augmentation (PAPER.md section 7): random resized crop, horizontal flip, resize; no colour.

Why cropping leaves the labels alone: a crop (and the resize after it) only re-maps pixels, so it is
a new camera matrix K for the same camera. The camera's pose, and so every 3D quantity in the camera
frame (the gripper poses, their relative transform, the action location), is unchanged; only K
changes, and `Augmented.K` carries the new one for anything that projects.

A horizontal flip is different: it shows the mirror image of the scene, so the label, the
proprioception and the location are mirrored too (`mirror.flip_*`, which keep rotations proper).
Colour augmentation is left out on purpose: the paper reports it hurts.

The crop follows torchvision's RandomResizedCrop (the likeliest code behind the paper): area
fraction uniform in `scale`, aspect log-uniform in `ratio`, redrawn when it does not fit. On a 16:9
frame an aspect of at most 4/3 cannot cover more than 75% of the area, so the top of the paper's
0.4-0.99 range is only reached on squarer frames; widen `ratio` to reach it on wide ones (at the
price of squashing the crop into the square input).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field

from embodiswap.models.policy.mirror import flip_intrinsics, flip_label, flip_point, flip_pose


class AugmentSettings(BaseModel):
    """Random resized crop and flip.

    Attributes:
        out_size: side of the square model input in pixels (224 for the released V-JEPA sizes).
        scale: range of the crop's area as a fraction of the frame's.
        ratio: range of the crop's aspect ratio (width / height), sampled log-uniformly.
        flip_prob: probability of a horizontal flip.
    """

    model_config = ConfigDict(frozen=True)

    out_size: int = Field(224, description="square model input side, pixels")
    scale: tuple[float, float] = Field((0.4, 0.99), description="crop area fraction range")
    ratio: tuple[float, float] = Field((3 / 4, 4 / 3), description="crop aspect ratio range (w/h)")
    flip_prob: float = Field(0.5, ge=0.0, le=1.0, description="horizontal flip probability")


@dataclass(frozen=True)
class Augmented:
    """One augmented sample.

    Attributes:
        frame: (3, S, S) float32 in [0, 1] ((3, T, S, S) for a clip).
        K: (3, 3) intrinsics of the output image (pixel centres at integer coordinates).
        flipped: whether it was mirrored.
        box: the crop (x0, y0, w, h) in source pixels.
        label: (9,) the label, mirrored if flipped (None if none was given).
        proprio: (4, 4) the current gripper pose, mirrored if flipped.
        location: (3,) the action location, mirrored if flipped.
    """

    frame: torch.Tensor
    K: np.ndarray
    flipped: bool
    box: tuple[int, int, int, int]
    label: np.ndarray | None = None
    proprio: np.ndarray | None = None
    location: np.ndarray | None = None


def to_chw_float(frame) -> torch.Tensor:
    """Frames to float32 in [0, 1], channels first.

    (H, W, 3) uint8 or (3, H, W) float -> (3, H, W); a clip (T, H, W, 3) uint8 -> (T, 3, H, W).
    """
    t = torch.as_tensor(np.asarray(frame)) if not isinstance(frame, torch.Tensor) else frame
    if t.shape[-1] == 3 and t.dim() in (3, 4) and not (t.dim() == 3 and t.shape[0] == 3):
        t = t.movedim(-1, -3)
    if t.dtype == torch.uint8:
        return t.float() / 255.0
    return t.float()


def sample_crop(height: int, width: int, settings: AugmentSettings, rng: np.random.Generator) -> tuple[int, int, int, int]:
    """A random crop box (x0, y0, w, h) with the settings' area and aspect ranges."""
    area = height * width
    log_r = (math.log(settings.ratio[0]), math.log(settings.ratio[1]))
    for _ in range(10):
        target = area * rng.uniform(*settings.scale)
        ratio = math.exp(rng.uniform(*log_r))
        w = int(round(math.sqrt(target * ratio)))
        h = int(round(math.sqrt(target / ratio)))
        if 0 < w <= width and 0 < h <= height:
            x0 = int(rng.integers(0, width - w + 1))
            y0 = int(rng.integers(0, height - h + 1))
            return x0, y0, w, h
    # Fallback for extreme frame shapes: the largest centred crop with an allowed aspect.
    ratio = min(max(width / height, settings.ratio[0]), settings.ratio[1])
    w = min(width, int(round(height * ratio)))
    h = min(height, int(round(w / ratio)))
    return (width - w) // 2, (height - h) // 2, w, h


def center_square_box(height: int, width: int) -> tuple[int, int, int, int]:
    """The largest centred square (x0, y0, s, s): the evaluation and deployment crop."""
    s = min(height, width)
    return (width - s) // 2, (height - s) // 2, s, s


def crop_intrinsics(K: np.ndarray, box: tuple[int, int, int, int], out_size: int) -> np.ndarray:
    """Intrinsics after cropping `box` and resizing it to out_size x out_size (pixel centres at integers)."""
    x0, y0, w, h = box
    sx, sy = out_size / w, out_size / h
    K2 = np.array(K, dtype=np.float64, copy=True)
    K2[0, 0] *= sx
    K2[1, 1] *= sy
    K2[0, 1] *= sx
    K2[0, 2] = (K2[0, 2] - x0 + 0.5) * sx - 0.5
    K2[1, 2] = (K2[1, 2] - y0 + 0.5) * sy - 0.5
    return K2


def crop_resize(frame: torch.Tensor, box: tuple[int, int, int, int], out_size: int) -> torch.Tensor:
    """(3, H, W) -> (3, S, S), or (T, 3, H, W) -> (T, 3, S, S): crop, then antialiased bilinear resize."""
    x0, y0, w, h = box
    single = frame.dim() == 3
    crop = frame[..., y0 : y0 + h, x0 : x0 + w]
    crop = crop.unsqueeze(0) if single else crop
    out = F.interpolate(crop, size=(out_size, out_size), mode="bilinear", align_corners=False, antialias=True)
    return (out[0] if single else out).clamp(0.0, 1.0)


def augment(
    frame,
    K: np.ndarray,
    rng: np.random.Generator,
    settings: AugmentSettings = AugmentSettings(),
    label: np.ndarray | None = None,
    proprio: np.ndarray | None = None,
    location: np.ndarray | None = None,
    train: bool = True,
) -> Augmented:
    """Augment one sample (train) or apply the deterministic evaluation crop (train=False).

    Args:
        frame: (H, W, 3) uint8 or (3, H, W) float in [0, 1]; or a clip (T, H, W, 3) uint8, which
            gets one crop and one flip for all its frames and comes out as (3, T, S, S).
        K: (3, 3) intrinsics of `frame`.
        rng: the random generator (one per worker, seeded, for reproducible runs).
        settings: crop and flip settings.
        label: (9,) relative-pose label; proprio: (4, 4) gripper pose; location: (3,) point,
            all in the camera frame; mirrored when the sample is flipped.
        train: False gives the centred square crop, no flip.
    """
    img = to_chw_float(frame)  # (3, H, W) or (T, 3, H, W)
    h, w = img.shape[-2:]
    box = sample_crop(h, w, settings, rng) if train else center_square_box(h, w)
    out = crop_resize(img, box, settings.out_size)
    K2 = crop_intrinsics(K, box, settings.out_size)
    flipped = bool(train and rng.uniform() < settings.flip_prob)
    if flipped:
        out = out.flip(-1)
        K2 = flip_intrinsics(K2, settings.out_size)
        label = None if label is None else flip_label(np.asarray(label))
        proprio = None if proprio is None else flip_pose(np.asarray(proprio))
        location = None if location is None else flip_point(np.asarray(location))
    if out.dim() == 4:
        out = out.transpose(0, 1)  # (3, T, S, S): the layout video backbones take
    return Augmented(out, K2, flipped, box, label, proprio, location)
