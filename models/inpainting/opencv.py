"""Per-frame OpenCV inpainting (Telea or Navier-Stokes) of the masked actor."""

from __future__ import annotations

import cv2
import numpy as np

from embodiswap.models.protocols import ClipFrames

_METHODS = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}


class OpenCVInpaint:
    """`cv2.inpaint` on each frame, the mask dilated so the actor's soft edge goes too.

    Args:
        radius_px: inpainting neighbourhood radius.
        dilate_px: grow the mask by this many pixels first.
        method: "telea" or "ns".
    """

    CHEAP_TO_BUILD = True
    """Its constructor loads nothing: `check_backend_options` builds it to check given options early."""

    def __init__(self, radius_px: int = 5, dilate_px: int = 3, method: str = "telea") -> None:
        if method not in _METHODS:
            raise ValueError(f"unknown OpenCV inpainting method {method!r}; known: {', '.join(_METHODS)}")
        self.radius_px, self.dilate_px, self.flag = radius_px, dilate_px, _METHODS[method]

    def __call__(self, clip: ClipFrames, mask: np.ndarray) -> np.ndarray:
        out = np.empty_like(clip.rgb)
        kernel = np.ones((2 * self.dilate_px + 1,) * 2, np.uint8) if self.dilate_px > 0 else None
        for t, (frame, m) in enumerate(zip(clip.rgb, mask)):
            m8 = m.astype(np.uint8) * 255
            if kernel is not None:
                m8 = cv2.dilate(m8, kernel)
            out[t] = cv2.inpaint(frame, m8, self.radius_px, self.flag) if m8.any() else frame
        return out
