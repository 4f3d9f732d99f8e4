"""The true hand-free background of the source: the upper bound of inpainting."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.annotations import require_annotations
from embodiswap.models.protocols import ClipFrames


class AnnotationBackground:
    """Reads `annotations/background_rgb`."""

    def __call__(self, clip: ClipFrames, mask: np.ndarray) -> np.ndarray:
        require_annotations(clip, ("background_rgb",), "inpaint")
        return np.asarray(clip.annotations["background_rgb"], dtype=np.uint8)
