"""A scale-anchored depth from the hand, for clips without a depth model (DESIGN.md).

The only metric anchor in a plain video is the hand itself (the hand backend places it in
metres). This backend puts the scene on a fronto-parallel plane just behind the hand:
depth = the farthest hand keypoint's depth + `margin_m`, per frame, so the robot is drawn in
front of the scene near the hand (where it replaces the hand) but parts of the robot that
reach far behind the hand (the arm's base beyond the work surface) are hidden by the scene.
It is an assumption, not a measurement: `scene_occlusion` is True because it does occlude.
"""

from __future__ import annotations

import numpy as np

from embodiswap.models.protocols import ClipFrames, DepthEstimate, HandTrack


class HandAnchoredDepth:
    """Per-frame constant depth behind the hand.

    Args:
        margin_m: how far behind the hand's farthest keypoint the scene plane lies.
        default_m: the plane's depth when no frame of the clip has a hand.
    """

    CHEAP_TO_BUILD = True
    """Its constructor loads nothing: `check_backend_options` builds it to check given options early."""

    def __init__(self, margin_m: float = 0.10, default_m: float = 0.6) -> None:
        if margin_m < 0 or default_m <= 0:
            raise ValueError("margin_m must be >= 0 and default_m > 0")
        self.margin_m, self.default_m = margin_m, default_m

    def plane_depth_m(self, hands: HandTrack) -> np.ndarray:
        """(T,) the scene plane's depth per frame; frames without a hand interpolate."""
        valid = np.asarray(hands.valid, dtype=bool)
        T = len(valid)
        if not valid.any():
            return np.full(T, self.default_m, np.float32)
        far = np.asarray(hands.keypoints_3d, dtype=np.float64)[..., 2].max(axis=1) + self.margin_m
        idx = np.flatnonzero(valid)
        return np.interp(np.arange(T), idx, far[idx]).astype(np.float32)

    def __call__(self, clip: ClipFrames, hands: HandTrack) -> DepthEstimate:
        W, H = clip.size
        z = self.plane_depth_m(hands)
        return DepthEstimate(depth_m=np.broadcast_to(z[:, None, None], (clip.num_frames, H, W)), scene_occlusion=True)
