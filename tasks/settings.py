"""Typed settings of the pipeline: one model per step, from which the CLI and the dashboard form
are generated and each step's cache key is made.

A step's key covers only its own settings (plus its upstream keys), so changing one setting
recomputes that step and what depends on it, nothing else.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from embodiswap.models.registry import backend_names, check_backend_options
from embodiswap.robots.retarget import SmoothingSettings

ACTIONS: tuple[str, ...] = ("open", "close", "pour", "cut", "place")
BACKEND_STEPS: tuple[str, ...] = ("segment", "hands", "depth", "inpaint", "camera")


class _Settings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, use_attribute_docstrings=True)


class RetargetSettings(SmoothingSettings):
    """How the hand keypoints become the gripper pose: the hand's distance, then temporal smoothing."""

    hand_depth: Literal["auto", "measured", "fitted"] = "auto"
    """measured: where the depth backend measures the frames as seen (annotations with the actor's
    depth, UniDepth, Depth Anything), the hand is moved along its camera rays to the depth its palm
    keypoints have in the map (`lifting.scale_to_measured_depth`); fitted: the hand backend's own
    distance (a monocular detector's, from the hand's apparent size); auto: fitted when the hands
    backend knows the distance (`annotations`), measured otherwise. The hand-anchored plane
    measures nothing: fitted either way."""
    surface_offset_m: float = Field(0.008, ge=0.0, le=0.05)
    """measured: how far behind the skin the depth map sees the keypoints (joint centres) lie, metres."""
    max_depth_ratio: float = Field(1.5, ge=1.0)
    """measured: a frame whose hand the detector fitted more than this many times nearer or farther
    than the depth map measures gets no pose (`lifting.depth_ratio`: its 2D keypoints do not span a
    hand at that distance, a misfit); 1 keeps every frame."""
    palm_tilt: bool = True
    """measured: the hand is also turned so its palm (wrist and knuckles) lies at the depths the map
    measures there, each keypoint kept on its ray (`lifting.tilt_to_measured_depth`); a monocular
    detector's depths within the hand are its weakest part. False keeps the detector's tilt."""
    max_palm_turn_deg: float = Field(40.0, ge=0.0, le=180.0)
    """measured: a frame whose palm the depth map would turn by more than this many degrees gets no
    pose (`lifting.palm_tilts`: the measured depths contradict the detector's palm, which is then
    mostly flipped palm for back; the tilt limit `lifting.MAX_TILT_TURN_DEG`); 180 keeps every frame."""


class BackendChoice(_Settings):
    """A perception backend by name, with its options (weights paths and the like)."""

    name: str
    """Registered backend name, e.g. `annotations`, `mediapipe`."""
    options: dict[str, Any] = Field(default_factory=dict)
    """Keyword settings passed to the backend's constructor."""


class IKSettings(_Settings):
    max_position_error_m: float | None = None
    """Frames whose IK position error exceeds this are kept and marked invalid (None: the robot spec's, 1 mm)."""
    max_orientation_error_deg: float | None = None
    """Frames whose IK orientation error exceeds this are kept and marked invalid (None: the robot spec's, 0.6 deg)."""
    base: list[list[float]] | None = None
    """A fixed robot base pose T_world_base (4x4). None chooses it per clip (reachability with margin)."""


class PlacementChoice(_Settings):
    """How the robot base and the arm's start configuration are chosen per clip (`robots.placement`)."""

    cover_actor: bool = True
    """Where the clip has intrinsics K and an actor mask, also choose the base and the arm's
    configuration by how the robot's projected silhouette covers the dominant arm's mask (Dice on
    a coarse grid), so the robot's forearm takes the human forearm's place. Off: reach and the
    arm's look alone, the rule the simulator places its robot by (robots/sim has no mask)."""


class RenderSettings(_Settings):
    renderer: Literal["auto", "tiny", "egl"] = "auto"
    """PyBullet renderer: TinyRenderer (always), EGL (where the machine has it), or the best present."""
    feather_px: int = 0
    """Soften the robot's silhouette over this many pixels when compositing (0: hard edge)."""
    min_camera_distance_m: float = Field(0.05, ge=0.0)
    """A composite frame whose robot comes nearer the camera than this (its nearest rendered depth)
    is not valid, nor its label: the arm would be inside the wearer's head, and such frames show a
    link filling much of the image (the shared kitchen clip at a fixed base, frame 65: 98 % of the
    image, the camera inside a link). 0: no check."""


class LabelSettings(_Settings):
    lookahead_s: dict[str, float] = Field(
        default_factory=lambda: {"open": 0.2, "close": 0.2, "cut": 0.3, "place": 0.4, "pour": 0.5}
    )
    """Look-ahead per action, seconds: short for fast motions (open, close), long for pour (PAPER.md 4)."""
    location_noise_m: dict[str, float] = Field(default_factory=lambda: {"pour": 0.02})
    """Std of the Gaussian noise added to the action location per action (the paper's noisy pour)."""
    noise_seed: int = 0
    """Seed of the location noise, so labels are reproducible."""


class InspectSettings(_Settings):
    enabled: bool = True
    """Write a Rerun recording per clip."""
    jpeg_quality: int = 85
    """JPEG quality of the images in the recording."""


class QualitySettings(_Settings):
    hands_left: Literal["auto", "on", "off"] = "auto"
    """Look for human hands left on the composites: the `mediapipe` hand detector on every valid
    composite frame, a hand counted where the actor was (quality's `hands_left_share`). auto: when
    the hands backend is `mediapipe` (real video; it needs the detector's model bundle)."""


class StreamSettings(_Settings):
    """How the steps go through a clip; changes no result, so it is part of no cache key."""

    chunk_frames: int = Field(default=8, ge=1, le=4096)
    """Frames each step reads, processes and writes at a time (memory grows with it, not with the clip)."""


class PipelineSettings(_Settings):
    """Everything that decides the pipeline's outputs, step by step (`pipeline` only how they are made)."""

    robot: str = "ur10_2f85"
    """Built-in robot name, a path to a URDF, or a robot.json (a URDF with its calibration)."""
    segment: BackendChoice = BackendChoice(name="annotations")
    """Body segmentation backend."""
    hands: BackendChoice = BackendChoice(name="annotations")
    """3D hand (and camera) backend."""
    depth: BackendChoice = BackendChoice(name="annotations")
    """Metric depth backend."""
    inpaint: BackendChoice = BackendChoice(name="annotations")
    """Inpainting backend that removes the actor."""
    camera: BackendChoice = BackendChoice(name="annotations")
    """Camera motion backend (T_world_camera per frame): annotations, static, hands, vo (visual odometry)."""
    retarget: RetargetSettings = RetargetSettings()
    """The hand's distance (`retarget.hand_depth`) and temporal smoothing of the hand poses before IK (off by default, as in the paper)."""
    ik: IKSettings = IKSettings()
    placement: PlacementChoice = PlacementChoice()
    """Base placement per clip (`placement.cover_actor`: cover the actor mask); part of the ik step's key."""
    render: RenderSettings = RenderSettings()
    labels: LabelSettings = LabelSettings()
    quality: QualitySettings = QualitySettings()
    """What the quality step measures beyond the ground truth (`quality.hands_left`)."""
    inspect: InspectSettings = InspectSettings()
    pipeline: StreamSettings = StreamSettings()
    """Chunking of every step along time (`pipeline.chunk_frames`); in no step's key."""

    @field_validator("segment", "hands", "depth", "inpaint", "camera")
    @classmethod
    def _known_backend(cls, v: BackendChoice, info) -> BackendChoice:
        known = backend_names(info.field_name)
        if v.name not in known:
            raise ValueError(f"unknown {info.field_name} backend {v.name!r}; known: {', '.join(known)}")
        if v.options:  # a mistyped option or a bad value is refused here, before a step runs (only then is the class imported)
            check_backend_options(info.field_name, v.name, v.options)
        return v

    def with_backends(self, choices: dict[str, str]) -> "PipelineSettings":
        """A copy with some backends replaced by name, e.g. {"hands": "mediapipe"}."""
        upd = {}
        for step, name in choices.items():
            if step not in BACKEND_STEPS:
                raise ValueError(f"--backend {step}={name}: {step!r} has no backends; steps with backends: {', '.join(BACKEND_STEPS)}")
            upd[step] = BackendChoice(name=name)
        return self.model_validate({**self.model_dump(), **{k: v.model_dump() for k, v in upd.items()}})
