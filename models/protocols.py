"""Interfaces between pipeline stages: what each perception backend takes and returns.

Every stage backend is a class constructed from its settings (keyword arguments, local weight
paths included) and called on a whole clip, so a backend can batch, track over time and
keep state (a model) across clips. Shapes are time-first; units are in the names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class ClipFrames:
    """One clip's input to the perception stages.

    Attributes:
        clip_id: the clip's id, for messages.
        rgb: (T, H, W, 3) uint8 frames.
        K: (3, 3) camera intrinsics, pixels.
        fps: frames per second.
        hand: the dominant hand if the source knows it ("left" or "right"), else None.
        annotations: ground-truth arrays of the source by name without the `annotations/`
            prefix (for example "keypoints_3d"), empty when the source has none.
    """

    clip_id: str
    rgb: np.ndarray
    K: np.ndarray
    fps: float
    hand: str | None = None
    annotations: Mapping[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.rgb.shape[2]), int(self.rgb.shape[1])


@dataclass(frozen=True)
class HandTrack:
    """The dominant hand over a clip, and the camera motion.

    Attributes:
        keypoints_2d: (T, 21, 2) float32, pixels, in the order of `robots.geometry.KEYPOINT_NAMES`.
        keypoints_3d: (T, 21, 3) float32, metres, camera frame.
        valid: (T,) bool, a hand was found in the frame.
        camera_pose: (T, 4, 4) float64, T_world_camera (identity when unknown).
        hand: "left" or "right", the dominant hand.
        confidence: (T,) float32 in [0, 1].
    """

    keypoints_2d: np.ndarray
    keypoints_3d: np.ndarray
    valid: np.ndarray
    camera_pose: np.ndarray
    hand: str
    confidence: np.ndarray


@dataclass(frozen=True)
class DepthEstimate:
    """Metric scene depth.

    Attributes:
        depth_m: (T, H, W) float32, metres along the optical axis; +inf where the scene is
            known to be behind anything the robot could be (no occlusion).
        scene_occlusion: False when the backend has no real depth, so the robot is always
            drawn in front of the scene (recorded in the clip's attributes).
        actor_depth_m: (T, H, W) float32 the depth of the frames as seen, the actor included,
            where the backend measures it (a depth network run on the frames, the source's
            truth); None where it does not (the hand-anchored plane, none). The depth step
            reads it at the hand's keypoints (`depth/hand`) and retarget puts the hand at that
            distance: a monocular hand's distance, from its apparent size, is the least
            certain part of its pose.
    """

    depth_m: np.ndarray
    scene_occlusion: bool = True
    actor_depth_m: np.ndarray | None = None


class HandsBackend(Protocol):
    def __call__(self, clip: ClipFrames) -> HandTrack: ...


class SegmentationBackend(Protocol):
    def __call__(self, clip: ClipFrames, hands: HandTrack) -> np.ndarray:
        """(T, H, W) bool body mask of the actor's hand and forearm."""
        ...


class DepthBackend(Protocol):
    def __call__(self, clip: ClipFrames, hands: HandTrack) -> DepthEstimate: ...


class InpaintingBackend(Protocol):
    def __call__(self, clip: ClipFrames, mask: np.ndarray) -> np.ndarray:
        """(T, H, W, 3) uint8 frames with the masked actor removed."""
        ...
