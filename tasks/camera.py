"""camera: the camera pose of every frame, `camera/pose` (T, 4, 4) T_world_camera.

Backends (`--backend camera=NAME`): `annotations` (the source's truth), `static` (no motion:
one pose looking 45 degrees down in a z-up world; options level=False for identities),
`hands` (the poses the hands backend estimated, e.g. HaWoR's), and `vo`, the CPU default for
video: visual odometry of the background outside the actor mask (rotation from tracked
corners; no translation unless `use_depth` and a depth backend give it; the first camera looks 45
degrees down in a z-up world, as placement assumes). It runs after `segment` (the actor must be left out: it moves with the hand, not with
the head) and `depth`. `ik`, `render`, `labels` and `quality` take the poses from here, so the
robot base stays fixed in the world while the head turns.

Writes `camera/pose` (T, 4, 4) float64 and `camera/tracked` (T,) bool (False: the frame's
motion could not be measured and its pose is held).
"""

from __future__ import annotations

import numpy as np

from embodiswap.models.camera.base import CameraInputs
from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task

STEP = "camera"
VERSION = "4"  # 4: vo takes the all-corner rotation wherever it maps the images better (no margin); 3: vo checks its rotation against the one fitted to every corner (photometric_error) and solves a frame that lost the keyframe from the frame before; 2: vo rotation only by default (use_depth off), its measured translation fits the bearing rotation
UPSTREAM = ("ingest", "hands", "segment", "depth")
OUTPUTS = "camera"


def settings_of(settings) -> dict:
    return settings.camera.model_dump()


def read_camera_pose(ctx: StepContext) -> np.ndarray:
    """(T, 4, 4) T_world_camera from the camera step (the steps downstream read it here)."""
    return ctx.read("camera/pose")


def compute(ctx: StepContext) -> dict:
    name = ctx.settings.camera.name
    backend = load_backend("camera", name, **ctx.settings.camera.options)
    clip = ctx.clip
    depth = None
    if name == "vo" and clip.has_array("depth/metric"):  # any finite depth, looked for chunk by chunk
        if any(np.isfinite(ctx.read("depth/metric", frames=sel)).any() for sel in ctx.chunks()):
            depth = clip.frames("depth/metric")
    # the backend tracks over the whole clip; its image inputs are read frame by frame as it goes
    inputs = CameraInputs(
        actor_mask=clip.frames("segment/mask") if clip.has_array("segment/mask") else None,
        depth_m=depth,
        hands_camera_pose=ctx.read("hands/camera_pose") if clip.has_array("hands/camera_pose") else None,
    )
    track = backend(ctx.lazy_frames, inputs)
    T = ctx.num_frames
    pose = np.asarray(track.T_world_camera, dtype=np.float64)
    if pose.shape != (T, 4, 4) or not np.isfinite(pose).all():
        raise ValueError(f"camera backend {name!r} returned poses of shape {pose.shape} (finite: {bool(np.isfinite(pose).all())}), "
                         f"expected ({T}, 4, 4) finite")
    ctx.write("camera/pose", pose)
    ctx.write("camera/tracked", np.asarray(track.tracked, dtype=bool))
    return {"camera": {"backend": name, **track.info}}


task = make_task(STEP, compute, OUTPUTS)
