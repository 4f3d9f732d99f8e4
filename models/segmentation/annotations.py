"""The body mask from the source's ground truth."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.annotations import require_annotations
from embodiswap.models.protocols import ClipFrames, HandTrack


class AnnotationMask:
    """Reads `annotations/mask`."""

    def __call__(self, clip: ClipFrames, hands: HandTrack) -> np.ndarray:
        require_annotations(clip, ("mask",), "segment")
        return np.asarray(clip.annotations["mask"], dtype=bool)
