"""hands: the dominant hand's 21 keypoints in 2D and metric 3D (and the other hand's in 2D, for the
whole-actor mask), and the hands backend's camera poses (the `camera` step decides the poses used)."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.lifting import ActorHandTrack
from embodiswap.models.protocols import HandTrack
from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task

STEP = "hands"
VERSION = "7"  # 7: a mirrored pass (mediapipe mirror_pass), the mirrored frame's fit taken where the detector fitted the other hand; 6: the whole frame's duplicate fits of one hand merged (mediapipe); 3: the mediapipe backend's crop pass (small hands); 4: hands hanging down dropped; 5: a known acting hand takes a weakly labelled track
UPSTREAM = ("ingest",)
OUTPUTS = "hands"


def settings_of(settings) -> dict:
    return settings.hands.model_dump()


def read_track(ctx: StepContext) -> HandTrack:
    """The hands step's outputs as a HandTrack (an `ActorHandTrack` with the other hand's
    keypoints where the backend found them), for the steps downstream."""
    valid = ctx.read("hands/valid")
    other = {}
    if ctx.clip.has_array("hands/other_keypoints_2d"):
        other = {"other_keypoints_2d": ctx.read("hands/other_keypoints_2d"), "other_valid": ctx.read("hands/other_valid")}
    return ActorHandTrack(
        **other,
        keypoints_2d=ctx.read("hands/keypoints_2d"),
        keypoints_3d=ctx.read("hands/keypoints_3d"),
        valid=valid,
        camera_pose=ctx.read("hands/camera_pose"),
        hand=ctx.clip.acting_hand,
        confidence=ctx.read("hands/confidence") if ctx.clip.has_array("hands/confidence") else valid.astype(np.float32),
    )


def compute(ctx: StepContext) -> dict:
    backend = load_backend("hands", ctx.settings.hands.name, **ctx.settings.hands.options)
    # a tracker looks at the whole clip (dominant hand, gaps, smoothing): it gets every frame
    # through a lazy reader, one storage chunk in memory at a time; its outputs are small
    track: HandTrack = backend(ctx.lazy_frames)
    T = ctx.num_frames
    if track.keypoints_3d.shape != (T, 21, 3):
        raise ValueError(f"hands backend {ctx.settings.hands.name!r} returned keypoints_3d of shape {track.keypoints_3d.shape}, expected ({T}, 21, 3)")
    ctx.write("hands/keypoints_2d", np.asarray(track.keypoints_2d, np.float32))
    ctx.write("hands/keypoints_3d", np.asarray(track.keypoints_3d, np.float32))
    ctx.write("hands/valid", np.asarray(track.valid, bool))
    ctx.write("hands/camera_pose", np.asarray(track.camera_pose, np.float64))
    ctx.write("hands/confidence", np.asarray(track.confidence, np.float32))
    other_valid = getattr(track, "other_valid", None)
    if other_valid is not None:
        ctx.write("hands/other_keypoints_2d", np.asarray(track.other_keypoints_2d, np.float32))
        ctx.write("hands/other_valid", np.asarray(other_valid, bool))
    rate = float(np.mean(track.valid)) if T else 0.0
    # a clip where no hand was found is marked here (and its frames invalid downstream), never failed
    return {"hands_dominant": track.hand, "hands_detection_rate": rate, "hands_none_found": not bool(np.any(track.valid)),
            "hands_other_detection_rate": None if other_valid is None else (float(np.mean(other_valid)) if T else 0.0)}


task = make_task(STEP, compute, OUTPUTS)
