"""How each perception backend goes through a clip in chunks of frames (`pipeline.chunk_frames`).

A step never holds a whole clip of images: it reads, processes and writes `chunk_frames` frames
at a time. How a backend is fed depends on how far in time it looks (its reach):

- ``"frame"``: each output frame depends on its own input frame only (the ground-truth
  readers, OpenCV, LaMa and OmniEraser inpainting): the backend is called on each chunk alone. Exact.
- ``"window"``: each output frame depends on input frames at most ``reach`` frames away
  (GrabCut's majority vote over a frame's two neighbours: 1; temporal inpainting's sources
  within ``max_offset_frames``: 60): the backend is called on the chunk plus ``reach`` frames
  of context on each side, and only the chunk's frames are kept. Windows span at least
  ``reach`` frames of their own, so the context at most triples the work (and a clip that fits
  in one window, at most ``chunk + 2 reach`` frames, is one call). GrabCut is exact but for
  its own run-to-run spread (its k-means starts from OpenCV's global RNG, so two whole-clip
  calls differ in a few pixels too). Temporal inpainting fills each frame from the same
  source frames, but the homography of a pair may be solved the other way round (and
  inverted) than in a whole-clip call, which can move a filled pixel by a grey level or so.
  The stated tolerances are tested in tests/tasks/test_stream_chunks.py. A window holds at
  most ``chunk + 2 reach`` frames: bounded, but for temporal inpainting at 1080p (reach 60)
  that is up to 180 frames.
- ``"clip"``: the backend tracks over the whole clip (MediaPipe's tracker and its dominant-hand
  decision, visual odometry, the hand-anchored depth plane interpolated between hand frames):
  it gets the whole clip through lazy readers (`Clip.frames`), so it sees every frame while
  one storage chunk is decoded at a time, and its per-frame outputs are written chunk by chunk.
  Exact. A backend that converts the whole clip to an array itself (HaWoR, Depth Anything,
  SAM2's video predictor) then holds it, as it did before: their memory is their own.

Backends not in the table are treated as ``"clip"`` (correct for any backend, bounded only for
those that index frames one at a time).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

REACH: dict[str, dict[str, tuple[str, Any]]] = {
    "segment": {"annotations": ("frame", 0), "grabcut": ("window", 1)},
    "depth": {"annotations": ("frame", 0)},
    "inpaint": {"annotations": ("frame", 0), "opencv": ("frame", 0), "lama": ("frame", 0), "omnieraser": ("frame", 0),
                "temporal": ("window", "max_offset_frames")},
}


@dataclass(frozen=True)
class Plan:
    """How one backend is fed: ``mode`` ("frame", "window", "clip") and ``reach`` in frames."""

    mode: str
    reach: int = 0


def plan_for(stage: str, name: str, backend: Any = None) -> Plan:
    """The `Plan` of a stage's backend (its settings read from the built ``backend``, if given)."""
    mode, reach = REACH.get(stage, {}).get(name, ("clip", 0))
    if isinstance(reach, str):  # the reach is one of the backend's settings
        reach = int(getattr(backend, reach, 0)) if backend is not None else 0
    return Plan(mode, int(reach))


def windows(T: int, chunk_frames: int, plan: Plan) -> list[tuple[slice, slice]]:
    """(input frames, output frames) of each call: consecutive output chunks of at least
    ``chunk_frames`` (and, for a window plan, at least ``reach``) frames, each read with
    ``reach`` frames of context on both sides (clipped to the clip); one call for the whole clip
    when it is no longer than one window."""
    step = max(1, chunk_frames, plan.reach if plan.mode == "window" else 0)
    if plan.mode == "window" and T <= step + 2 * plan.reach:  # one window holds the clip: no context to repeat
        return [(slice(0, T), slice(0, T))]
    out = []
    for a in range(0, T, step):
        b = min(a + step, T)
        r = plan.reach if plan.mode == "window" else 0
        out.append((slice(max(0, a - r), min(T, b + r)), slice(a, b)))
    return out


def slice_track(track: Any, sel: slice) -> Any:
    """A hand track (a `HandTrack` dataclass, or its `ActorHandTrack` subclass) cut to frames
    ``sel``: every time-first array field sliced, the rest (the dominant hand) kept."""
    T = len(track.valid)
    upd = {}
    for f in fields(track):
        v = getattr(track, f.name)
        if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == T:
            upd[f.name] = v[sel]
    return replace(track, **upd)


def local(sel: slice, within: slice) -> slice:
    """Frames ``sel`` of the clip as a slice of the window ``within`` that contains them."""
    return slice(sel.start - within.start, sel.stop - within.start)
