"""Metric depth from the source's ground truth."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.annotations import require_annotations
from embodiswap.models.protocols import ClipFrames, DepthEstimate, HandTrack


class AnnotationDepth:
    """Reads the hand-free scene depth `annotations/background_depth`.

    The robot replaces the actor, so the depth it is composited against is the scene's without
    the actor (otherwise the human forearm would occlude the robot). Where the source has only
    the depth with the actor, `annotations/depth` is used. The depth with the actor, where the
    source has it, is the measurement of the hand's distance (`DepthEstimate.actor_depth_m`).
    """

    def __call__(self, clip: ClipFrames, hands: HandTrack) -> DepthEstimate:
        name = "background_depth" if "background_depth" in clip.annotations else "depth"
        require_annotations(clip, (name,), "depth")
        seen = np.asarray(clip.annotations["depth"], dtype=np.float32) if "depth" in clip.annotations else None
        return DepthEstimate(np.asarray(clip.annotations[name], dtype=np.float32), scene_occlusion=True, actor_depth_m=seen)
