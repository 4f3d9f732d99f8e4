"""The wearer's skin: a clip's own skin colour, and bare arms entering the image that no hand
detector found.

A hand detector misses hands it sees badly (blurred, small, seen edge-on), and a missed hand
stays in the composites. In first-person video the wearer's arms enter the image at its border,
and their skin has the colour of the hands the tracks did find. So:

- `learn_skin`: the clip's skin colour is learnt from pixels on the tracked hands' bones (drawn
  thick on up to `SKIN_SAMPLE_FRAMES` frames spread over the clip; `GrabCutMask.learn_skin`),
  against the pixels outside every tracked arm's seed region (hand, forearm band to the border
  and a ring around them), as two smoothed colour histograms (YCrCb, 8 x 32 x 32 bins); their
  ratio with a prior of `SKIN_PRIOR` is each colour's probability of being skin.
  Colours common in the clip's background (a wooden table, a floor) get a low probability even
  where they look like skin.
- `wearer_arms`: in one frame, the regions of probable skin (hysteresis: pixels over
  `SKIN_LOW` joined to a core over `SKIN_HIGH`) that are shaped like an arm entering the image:
  they touch its bottom, left or right border, are elongated (`ARM_ELONGATION`), solid
  (`ARM_SOLIDITY`: not a thin rim or arc), between `ARM_AREA` times the tracked hands' median
  area, and lie mostly outside the mask already made.
- `wearer_arms(..., near=)`: the same arm a frame later. Where the arm's end at the border is in
  shadow or blurred, its skin region stops short of the border (the Ego4D GIF clip's sponge hand
  in frames 36-48, 20 px from the bottom edge, its core under `SKIN_HIGH`). A region that
  overlaps `near` (the arms masked in the neighbouring frame, grown by `NEAR_GROWTH`) by
  `NEAR_OVERLAP` of its area, apart from the frame's mask (a skin-coloured thing beside a masked
  hand is most often what it holds or touches: the spray clip's red cloth, the kitchen plate's
  rim), need neither touch the border nor hold a core; its shape, area and colour are judged as
  before. `GrabCutMask._skin_arms` carries the arms forward and backward
  through the clip's frames this way.

Without enough skin pixels to learn from (`SKIN_MIN_PIXELS`: no hand tracked) nothing is added.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from embodiswap.models.masks import grow_mask
from embodiswap.robots.geometry import HAND_BONES

SKIN_BINS = (8, 32, 32)
"""Histogram bins over Y, Cr and Cb (brightness coarse, colour fine)."""
SKIN_PRIOR = 0.05
"""The prior probability that a pixel is skin, in the posterior of a colour."""
SKIN_SAMPLE_FRAMES = 24
"""Frames with a tracked hand the colours are learnt on (spread over the clip)."""
SKIN_MIN_PIXELS = 500
"""Fewer skin pixels than this over the sampled frames: no model (nothing added)."""
SKIN_HIGH, SKIN_LOW = 0.5, 0.3
"""Hysteresis on the skin probability: a region of pixels over SKIN_LOW counts if it holds one over SKIN_HIGH."""
ARM_AREA = (0.5, 12.0)
"""An arm region's area, in multiples of the tracked hands' median keypoint-hull area."""
ARM_ELONGATION = 1.8
"""An arm region's longer side over its shorter one (its minimum-area rectangle) is at least this."""
ARM_SOLIDITY = 0.6
"""An arm region's area over its convex hull's is at least this (a plate's rim is an arc: less)."""
ARM_COVERED = 0.5
"""A region with at least this share inside the mask already made is that mask's."""
BORDER_SHARE = 0.01
"""A region touches the border when it comes within this share of the image width of it (at least 3 px)."""
NEAR_GROWTH = 0.04
"""The neighbouring frame's arms are grown by this share of the image width (a hand moves 10-25 px
a frame in the 384 px GIF clip) before a region's overlap with them is taken."""
NEAR_OVERLAP = 0.3
"""A region with at least this share on the neighbouring frame's grown arms continues them."""


@dataclass(frozen=True)
class SkinModel:
    """A clip's skin colour: `lut` the probability of skin per quantised colour (`SKIN_BINS`),
    `hand_area_px` the tracked hands' median keypoint-hull area, `pixels` how many skin pixels
    it was learnt from."""

    lut: np.ndarray
    hand_area_px: float
    pixels: int

    def probability(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W) float32 probability of skin of an RGB frame's pixels (lightly smoothed)."""
        p = self.lut[quantise(rgb)].astype(np.float32)
        return cv2.GaussianBlur(p, (5, 5), 0)


def quantise(rgb: np.ndarray) -> np.ndarray:
    """(H, W) int bin index of each RGB pixel in the YCrCb histogram."""
    y = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YCrCb).astype(np.int32)
    by, bc, bb = SKIN_BINS
    return ((y[..., 0] * by) >> 8) * bc * bb + ((y[..., 1] * bc) >> 8) * bb + ((y[..., 2] * bb) >> 8)


def _smooth(hist: np.ndarray) -> np.ndarray:
    h = hist.reshape(SKIN_BINS).astype(np.float32)
    h = np.stack([cv2.GaussianBlur(s, (5, 5), 1.0) for s in h])  # over Cr, Cb within each Y
    k = np.array([0.25, 0.5, 0.25], np.float32)
    padded = np.concatenate([h[:1], h, h[-1:]])
    return (k[0] * padded[:-2] + k[1] * padded[1:-1] + k[2] * padded[2:]).ravel()  # over Y


def hull_area(uv: np.ndarray) -> float:
    """The keypoints' (21, 2) convex hull area, pixels."""
    return float(cv2.contourArea(cv2.convexHull(np.round(np.asarray(uv)).astype(np.float32))))


def bone_mask(uv: np.ndarray, height: int, width: int, thickness_px: int) -> np.ndarray:
    """(H, W) bool: a hand's bones (keypoints (21, 2) pixels) drawn `thickness_px` thick."""
    m = np.zeros((height, width), np.uint8)
    pts = np.round(np.clip(np.asarray(uv, np.float64), -1e5, 1e5)).astype(np.int32)
    for a, b in HAND_BONES:
        cv2.line(m, tuple(map(int, pts[a])), tuple(map(int, pts[b])), 1, max(1, int(thickness_px)))
    return m > 0


def learn_skin(samples, hand_area_px: float) -> SkinModel | None:
    """The clip's skin colour (module docstring) from `samples`: (rgb (H, W, 3), skin (H, W) bool,
    background (H, W) bool) per sampled frame: the pixels on the tracked hands and those far from
    any of the actor's. None with fewer than `SKIN_MIN_PIXELS` skin pixels."""
    n_bins = int(np.prod(SKIN_BINS))
    skin, back = np.zeros(n_bins), np.zeros(n_bins)
    for rgb, on_skin, background in samples:
        q = quantise(rgb)
        skin += np.bincount(q[on_skin], minlength=n_bins)
        back += np.bincount(q[background][::4], minlength=n_bins)
    if skin.sum() < SKIN_MIN_PIXELS or back.sum() == 0:
        return None
    ps, pb = _smooth(skin) / skin.sum(), _smooth(back) / back.sum()
    lut = SKIN_PRIOR * ps / (SKIN_PRIOR * ps + (1 - SKIN_PRIOR) * pb + 1e-12)
    return SkinModel(lut.astype(np.float32), float(hand_area_px), int(skin.sum()))


def wearer_arms(model: SkinModel, rgb: np.ndarray, mask: np.ndarray, exclude: np.ndarray | None = None,
                near: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: the frame's arm-shaped regions of skin outside `mask` (module docstring);
    `exclude` (H, W) bool: where nothing is added (an object found not to be the wearer's);
    `near` (H, W) bool: the arms of the neighbouring frame, grown (a region on them continues an
    arm, border and core or not)."""
    H, W = mask.shape
    out = np.zeros((H, W), bool)
    if model.hand_area_px <= 0:
        return out
    p = model.probability(rgb)
    weak = cv2.morphologyEx((p > SKIN_LOW).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, comp, stats, _ = cv2.connectedComponentsWithStats(weak, connectivity=8)
    e = max(3, int(round(BORDER_SHARE * W)))
    lo, hi = ARM_AREA[0] * model.hand_area_px, ARM_AREA[1] * model.hand_area_px
    for i in range(1, n):
        x, y, w, h, area = (int(s) for s in stats[i])
        if not lo <= area <= hi:
            continue
        region = comp[y:y + h, x:x + w] == i
        continues = near is not None and near[y:y + h, x:x + w][region].mean() >= NEAR_OVERLAP and not _touches(region, mask, x, y)
        if not continues and not (y + h >= H - e or x <= e or x + w >= W - e):
            continue
        if not continues and not (p[y:y + h, x:x + w][region] > SKIN_HIGH).any():
            continue
        if mask[y:y + h, x:x + w][region].mean() >= ARM_COVERED:
            continue
        if exclude is not None and exclude[y:y + h, x:x + w][region].mean() >= 0.5:
            continue
        contour = max(cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0], key=cv2.contourArea)
        (_, _), (rw, rh), _ = cv2.minAreaRect(contour)
        if max(rw, rh) < ARM_ELONGATION * max(min(rw, rh), 1.0):
            continue
        if area < ARM_SOLIDITY * max(cv2.contourArea(cv2.convexHull(contour)), 1.0):
            continue
        out[y:y + h, x:x + w] |= region
    return out & ~mask


def _touches(region: np.ndarray, mask: np.ndarray, x: int, y: int) -> bool:
    """Whether a region (its box's pixels at x, y) comes within 2 px of `mask`."""
    H, W = mask.shape
    h, w = region.shape
    a, b, c, d = max(0, y - 2), min(H, y + h + 2), max(0, x - 2), min(W, x + w + 2)
    pad = np.zeros((b - a, d - c), np.uint8)
    pad[y - a:y - a + h, x - c:x - c + w] = region
    return bool((cv2.dilate(pad, np.ones((5, 5), np.uint8)) > 0)[mask[a:b, c:d]].any())


def grown_arms(arms: np.ndarray) -> np.ndarray:
    """(H, W) bool arms of a frame grown by `NEAR_GROWTH` of its width: `wearer_arms`' `near`."""
    return grow_mask(arms, max(1, int(round(NEAR_GROWTH * arms.shape[1]))))
