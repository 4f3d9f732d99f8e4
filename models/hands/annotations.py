"""Hands from the source's ground truth (synthetic clips, HOI4D): the upper bound of the stage."""

from __future__ import annotations

import numpy as np

from embodiswap.models.protocols import ClipFrames, HandTrack

REQUIRED = ("keypoints_2d", "keypoints_3d", "hand_valid", "camera_pose")


def require_annotations(clip: ClipFrames, names: tuple[str, ...], stage: str) -> None:
    """Fail clearly when a clip has no ground truth for an `annotations` backend."""
    missing = [n for n in names if n not in clip.annotations]
    if missing:
        raise ValueError(
            f"clip {clip.clip_id}: the 'annotations' {stage} backend needs the source's ground truth "
            f"annotations/{', annotations/'.join(missing)}, which this clip does not have; "
            f"choose another backend, e.g. --backend {stage}=<name>"
        )


class AnnotationHands:
    """Reads `annotations/keypoints_*`, `hand_valid` and `camera_pose` of the clip."""

    DISTANCE_KNOWN = True
    """The hand's distance is the source's truth: retarget's `hand_depth: auto` keeps it rather than
    moving the hand to a depth map's measurement (a backend without this attribute estimates it)."""

    def __call__(self, clip: ClipFrames) -> HandTrack:
        require_annotations(clip, REQUIRED, "hands")
        a = clip.annotations
        valid = np.asarray(a["hand_valid"], dtype=bool)
        return HandTrack(
            keypoints_2d=np.asarray(a["keypoints_2d"], dtype=np.float32),
            keypoints_3d=np.asarray(a["keypoints_3d"], dtype=np.float32),
            valid=valid,
            camera_pose=np.asarray(a["camera_pose"], dtype=np.float64),
            hand=clip.hand or "right",
            confidence=valid.astype(np.float32),
        )
