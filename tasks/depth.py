"""depth: metric scene depth along the optical axis, the robot is composited against it."""

from __future__ import annotations

import numpy as np

from embodiswap.models.hands.lifting import depth_at_keypoints
from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.chunking import local, plan_for, slice_track, windows
from embodiswap.tasks.hands import read_track

STEP = "depth"
VERSION = "2"  # 2: depth/hand, the measured depth at the hand's keypoints
UPSTREAM = ("ingest", "hands")
OUTPUTS = "depth"


def settings_of(settings) -> dict:
    return settings.depth.model_dump()


def compute(ctx: StepContext) -> dict:
    name = ctx.settings.depth.name
    backend = load_backend("depth", name, **ctx.settings.depth.options)
    track = read_track(ctx)
    plan = plan_for("depth", name, backend)
    T = ctx.num_frames
    W, H = ctx.clip.info.size
    occlusion = True
    uv, valid = np.asarray(track.keypoints_2d), np.asarray(track.valid, bool)
    at_hand = np.full((T, 21), np.nan, np.float32)
    with ctx.writer("depth/metric", (H, W), np.float32) as w:
        if plan.mode == "clip":  # e.g. the hand-anchored plane, interpolated over the whole clip (a broadcast view)
            est = backend(ctx.lazy_frames, track)
            calls = [(slice(0, T), slice(0, T), est)]
        else:
            calls = ((win, keep, backend(ctx.frames_of(win), slice_track(track, win)))
                     for win, keep in windows(T, ctx.chunk_frames, plan))
        for win, keep, est in calls:
            n = win.stop - win.start
            if np.shape(est.depth_m) != (n, H, W):
                raise ValueError(f"depth backend {name!r} returned shape {np.shape(est.depth_m)}, expected {(n, H, W)}")
            for sel in (ctx.chunks() if plan.mode == "clip" else [keep]):  # as segment and inpaint write
                w.append(np.asarray(est.depth_m[local(sel, win)], dtype=np.float32))
                if est.actor_depth_m is not None:
                    at_hand[sel] = depth_at_keypoints(est.actor_depth_m[local(sel, win)], uv[sel], valid[sel])
            occlusion = occlusion and bool(est.scene_occlusion)
    # NaN where the backend measures no actor (the hand-anchored plane) or there is no hand
    ctx.write("depth/hand", at_hand)
    # Recorded on the clip so every consumer knows whether scene objects can hide the robot.
    return {"depth_scene_occlusion": occlusion, "depth_hand_measured": int(np.isfinite(at_hand).any(axis=1).sum())}


task = make_task(STEP, compute, OUTPUTS)
