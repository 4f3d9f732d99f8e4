"""What a camera backend takes and returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from embodiswap.models.protocols import ClipFrames


@dataclass(frozen=True)
class CameraInputs:
    """What the `camera` step hands a backend besides the frames.

    Attributes:
        actor_mask: (T, H, W) bool, the actor's pixels (moving with the hand, not the scene).
        depth_m: (T, H, W) float32 metric scene depth, or None when the depth backend has none
            (+inf everywhere).
        hands_camera_pose: (T, 4, 4) T_world_camera written by the hands backend (HaWoR
            estimates it; the embedded MediaPipe backend writes identities).
    """

    actor_mask: np.ndarray | None = None
    depth_m: np.ndarray | None = None
    hands_camera_pose: np.ndarray | None = None


@dataclass(frozen=True)
class CameraTrack:
    """Camera poses of a clip.

    Attributes:
        T_world_camera: (T, 4, 4) float64 camera-to-world poses, OpenCV camera axes (x right,
            y down, z forward).
        tracked: (T,) bool, the frame's motion was measured (False: held from the frame before).
        info: small JSON-able facts about the estimate (method, inliers) for the clip's attributes.
    """

    T_world_camera: np.ndarray
    tracked: np.ndarray
    info: dict = field(default_factory=dict)


class CameraBackend(Protocol):
    def __call__(self, clip: ClipFrames, inputs: CameraInputs) -> CameraTrack: ...


def level_world_pose(pitch_deg: float) -> np.ndarray:
    """T_world_camera (4, 4) of a camera at the world origin looking `pitch_deg` below the horizon.

    For backends that measure no world frame (`vo`, `static`): the world's z axis is up (what
    robot placement assumes, `PlacementSettings.world_up`) and the first camera's x axis is the
    world's x. An egocentric camera looks down at the hands, about 45 degrees.
    """
    p = np.deg2rad(pitch_deg)
    T = np.eye(4)
    T[:3, 0] = (1.0, 0.0, 0.0)
    T[:3, 1] = (0.0, -np.sin(p), -np.cos(p))
    T[:3, 2] = (0.0, np.cos(p), -np.sin(p))
    return T
