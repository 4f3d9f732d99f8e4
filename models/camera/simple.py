"""Camera backends that measure nothing: the source's truth, a still camera, the hands backend's poses."""

from __future__ import annotations

import numpy as np

from embodiswap.models.camera.base import CameraInputs, CameraTrack, level_world_pose
from embodiswap.models.hands.annotations import require_annotations
from embodiswap.models.protocols import ClipFrames


class AnnotationCamera:
    """The source's true camera poses (`annotations/camera_pose`)."""

    def __call__(self, clip: ClipFrames, inputs: CameraInputs) -> CameraTrack:
        require_annotations(clip, ("camera_pose",), "camera")
        T = np.asarray(clip.annotations["camera_pose"], dtype=np.float64)
        return CameraTrack(T, np.ones(len(T), bool), {"method": "annotations"})


class StaticCamera:
    """A camera that does not move: one pose for every frame.

    Args:
        pitch_deg: the camera looks this far below the horizon of a z-up world
            (`level_world_pose`); 0 with `level=False` gives identities (the world is the camera's frame).
        level: False: identity poses.
    """

    CHEAP_TO_BUILD = True
    """Its constructor loads nothing: `check_backend_options` builds it to check given options early."""

    def __init__(self, pitch_deg: float = 45.0, level: bool = True) -> None:
        self.pose = level_world_pose(pitch_deg) if level else np.eye(4)

    def __call__(self, clip: ClipFrames, inputs: CameraInputs) -> CameraTrack:
        T = clip.num_frames
        return CameraTrack(np.tile(self.pose, (T, 1, 1)), np.zeros(T, bool), {"method": "static"})


class HandsCamera:
    """The camera poses the hands backend estimated with the hands (HaWoR's SLAM poses)."""

    def __call__(self, clip: ClipFrames, inputs: CameraInputs) -> CameraTrack:
        if inputs.hands_camera_pose is None:
            raise ValueError(f"clip {clip.clip_id}: the 'hands' camera backend needs hands/camera_pose from the hands step")
        T = np.asarray(inputs.hands_camera_pose, dtype=np.float64)
        return CameraTrack(T, np.ones(len(T), bool), {"method": "hands backend"})
