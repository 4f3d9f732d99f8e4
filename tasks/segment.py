"""segment: the actor's body mask: both hands and forearms (`segment/mask`, what is removed) and
the dominant arm alone (`segment/dominant_mask`, what the robot replaces).

It depends on `hands` as well as `ingest`: the embedded default grows the mask from the hand
keypoints, and the paper's SAM2 is prompted with points from them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from embodiswap.models.registry import load_backend
from embodiswap.tasks.base import StepContext, make_task
from embodiswap.tasks.chunking import local, plan_for, slice_track, windows
from embodiswap.tasks.hands import read_track

STEP = "segment"
VERSION = "12"  # 12: bare arms carried to the neighbouring frames where their end leaves the border (skin.wearer_arms near); 11: forearm directions chosen once over the whole clip, not per window (GrabCutMask.clip_forearms); 10: bare arms at the border found by the clip's skin colour (grabcut skin_arms); 9: a hand the detector finds is parted from the dominant arm along the track's forearm directions; 8: that path keeps near the priors (PRIOR_WEIGHT 0.3); 7: a track's forearm directions chosen together (GrabCutMask.forearm_directions); 6: an other-hand track not joined to the image border is not the wearer's
UPSTREAM = ("ingest", "hands")
OUTPUTS = "segment"


def settings_of(settings) -> dict:
    return settings.segment.model_dump()


def compute(ctx: StepContext) -> dict:
    name = ctx.settings.segment.name
    backend = load_backend("segment", name, **ctx.settings.segment.options)
    track = read_track(ctx)
    # judged once over the whole clip (a run of the other hand spans windows); the windows then
    # leave those frames out of the actor
    flags = backend.other_not_wearer(ctx.lazy_frames, track) if hasattr(backend, "other_not_wearer") else None
    if flags is not None:
        track = dataclasses.replace(track, other_not_wearer=flags)
    # the forearm directions, one path through each run of a track's frames (a run spans windows)
    if hasattr(track, "forearm") and hasattr(backend, "clip_forearms"):
        dirs = backend.clip_forearms(ctx.lazy_frames, track)
        if dirs is not None:
            track = dataclasses.replace(track, forearm=dirs[0], other_forearm=dirs[1])
    # the clip's skin colour, learnt once over the whole clip (a window may hold no tracked hand)
    if getattr(backend, "skin_arms", False) and hasattr(backend, "learn_skin"):
        backend.skin_model = backend.learn_skin(ctx.lazy_frames, track)
    plan = plan_for("segment", name, backend)
    W, H = ctx.clip.info.size
    other_frames = skin_frames = 0
    with ctx.writer("segment/mask", (H, W), bool) as w_mask, ctx.writer("segment/dominant_mask", (H, W), bool) as w_dom:
        # chunk by chunk (with a window's context frames); a whole-clip backend gets lazy frames once
        calls = [(slice(0, ctx.num_frames), slice(0, ctx.num_frames))] if plan.mode == "clip" else windows(ctx.num_frames, ctx.chunk_frames, plan)
        for win, keep in calls:
            frames = ctx.lazy_frames if plan.mode == "clip" else ctx.frames_of(win)
            part = track if plan.mode == "clip" else slice_track(track, win)
            if hasattr(backend, "split_masks"):
                mask, dominant = backend.split_masks(frames, part)
            else:
                mask = dominant = backend(frames, part)
            n = win.stop - win.start
            if np.shape(mask) != (n, H, W) or np.shape(dominant) != (n, H, W):
                raise ValueError(f"segment backend {name!r} returned a mask of shape {np.shape(mask)}, expected {(n, H, W)}")
            for sel in (ctx.chunks() if plan.mode == "clip" else [keep]):  # write in chunks of frames
                at = local(sel, win)
                m, d = np.asarray(mask[at], dtype=bool), np.asarray(dominant[at], dtype=bool)
                w_mask.append(m)
                w_dom.append(d & m)
                other_frames += int(np.any(m & ~d, axis=(1, 2)).sum())
                grown = getattr(backend, "skin_grown", None)
                if grown is not None and len(grown) == n:
                    skin_frames += int(np.asarray(grown)[at].sum())
    out = {"segment_other_hand_frames": other_frames, "segment_not_wearer_frames": 0 if flags is None else int(flags.sum())}
    if getattr(backend, "skin_arms", False):
        out["segment_skin_arm_frames"] = skin_frames
    return out


task = make_task(STEP, compute, OUTPUTS)
