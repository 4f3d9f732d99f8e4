"""Mask operations the perception stages share (segmentation, inpainting)."""

from __future__ import annotations

import cv2
import numpy as np


def grow_mask(mask: np.ndarray, pixels: int) -> np.ndarray:
    """(H, W) bool mask dilated by `pixels` (a disc), unchanged for 0."""
    if pixels <= 0:
        return mask
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * pixels + 1, 2 * pixels + 1))
    return cv2.dilate(mask.astype(np.uint8), k) > 0
