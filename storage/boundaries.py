"""Therblig action boundaries of a dataset: `<dataset>.zarr/boundaries.json` (PAPER.md section 5).

EPIC-KITCHENS, HOI4D and Ego4D draw their action boundaries for classification; the paper
re-annotates them with Therbligs: an action starts when the tool object is grasped and ends
before the end of the "use" sub-action, and the annotator records the dominant hand. One file
per dataset holds, per clip:

```json
{"version": 1,
 "clips": {"epic-P01_11_0": {"start": 3, "end": 40, "hand": "right",
                             "sub_actions": [{"name": "grasp", "start": 3, "end": 6},
                                             {"name": "use", "start": 7, "end": 40}],
                             "origin": "manual", "note": ""}}}
```

Frames are the clip's own, 0-based, both ends included. The pipeline applies the file: the
`labels` step's key includes the clip's start and end (so changing them reruns `labels` and what
follows, nothing else) and frames outside them get no label; a boundary's hand is the clip's
dominant hand when the clip is (re)made from its source. Writes are atomic (a temporary file
renamed into place) under an exclusive lock, so the dashboard and the CLI can both edit.
"""

from __future__ import annotations

import fcntl
import json
import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

FILE_NAME = "boundaries.json"
FILE_VERSION = 1
# The Therblig sub-actions the paper names, plus the classic ones; other names are refused.
THERBLIGS: tuple[str, ...] = ("reach", "grasp", "transport", "use", "release", "hold", "wait", "position", "inspect",
                              "search", "select", "assemble", "disassemble", "rest")


class BoundaryError(ValueError):
    """A boundary file or a boundary cannot be used; the message names the clip and the fix."""


class SubAction(BaseModel):
    """One Therblig sub-action of a clip, frames `start`..`end` (0-based, both included)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    start: int = Field(ge=0)
    end: int = Field(ge=0)

    @model_validator(mode="after")
    def _check(self) -> "SubAction":
        if self.name not in THERBLIGS:
            raise ValueError(f"sub-action {self.name!r} is not a Therblig; known: {', '.join(THERBLIGS)}")
        if self.end < self.start:
            raise ValueError(f"sub-action {self.name} ends (frame {self.end}) before it starts (frame {self.start})")
        return self


class ClipBoundary(BaseModel):
    """The used sub-action of one clip.

    Attributes:
        start: first frame of the action (the tool object is grasped), 0-based.
        end: last frame of the action (the post-condition holds), 0-based, included.
        hand: the dominant hand of the interaction; None keeps the clip's.
        sub_actions: optional Therblig spans inside the clip.
        origin: "manual" (a person set it) or "proposed" (`embodiswap boundaries propose`).
        note: free text (why, who).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    start: int = Field(ge=0)
    end: int = Field(ge=0)
    hand: Literal["left", "right"] | None = None
    sub_actions: list[SubAction] = Field(default_factory=list)
    origin: Literal["manual", "proposed"] = "manual"
    note: str = ""

    @model_validator(mode="after")
    def _check(self) -> "ClipBoundary":
        if self.end < self.start:
            raise ValueError(f"end (frame {self.end}) is before start (frame {self.start})")
        return self

    def key_part(self) -> dict[str, Any]:
        """What the labels step depends on: the span only (the hand acts when the clip is made)."""
        return {"start": self.start, "end": self.end}

    def check_frames(self, num_frames: int, clip_id: str) -> None:
        """Raise `BoundaryError` unless the boundary lies inside a clip of `num_frames` frames."""
        last = max(num_frames - 1, 0)
        spans = [("the action", self.start, self.end)] + [(f"sub-action {s.name}", s.start, s.end) for s in self.sub_actions]
        for what, _start, end in spans:
            if end > last:
                raise BoundaryError(f"clip {clip_id}: {what} ends at frame {end} but the clip has frames 0..{last}. "
                                    f"Fix: set its end to at most {last}")


class Boundaries(BaseModel):
    """The whole file: version and clip id -> boundary."""

    model_config = ConfigDict(extra="forbid")

    version: int = FILE_VERSION
    clips: dict[str, ClipBoundary] = Field(default_factory=dict)


def boundaries_path(dataset: str | os.PathLike) -> Path:
    """Where a dataset's boundary file lives: inside the dataset folder, beside `zarr.json`."""
    return Path(dataset) / FILE_NAME


def load(dataset: str | os.PathLike) -> Boundaries:
    """The dataset's boundaries (empty when it has no file).

    Raises:
        BoundaryError: the file is not valid JSON or not a boundary file (the message says where).
    """
    path = boundaries_path(dataset)
    if not path.is_file():
        return Boundaries()
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BoundaryError(f"{path} is not valid JSON ({exc}). Fix: correct the file, or delete it to start over") from None
    return parse(data, str(path))


def parse(data: Any, where: str = "boundaries") -> Boundaries:
    """Validate a boundary document (a dict as in the file)."""
    try:
        b = Boundaries.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first["loc"])
        raise BoundaryError(f"{where}: {loc}: {first['msg']}. Fix: see the format in storage/boundaries.py") from None
    if b.version != FILE_VERSION:
        raise BoundaryError(f"{where}: version {b.version} is not {FILE_VERSION}. Fix: write it again with this embodiswap")
    return b


def clip_boundary(dataset: str | os.PathLike, clip_id: str) -> ClipBoundary | None:
    """One clip's boundary, or None."""
    return load(dataset).clips.get(clip_id)


@contextmanager
def _locked(dataset: Path) -> Iterator[None]:
    lock = dataset / f".{FILE_NAME}.lock"
    with open(lock, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def save(dataset: str | os.PathLike, boundaries: Boundaries) -> Path:
    """Write the whole file atomically (a temporary file, then a rename)."""
    dataset = Path(dataset)
    if not dataset.is_dir():
        raise BoundaryError(f"no dataset at {dataset}. Fix: give the dataset folder (--data DS.zarr)")
    with _locked(dataset):
        return _write(dataset, boundaries)


def _write(dataset: Path, boundaries: Boundaries) -> Path:
    path = boundaries_path(dataset)
    tmp = path.with_name(f".{FILE_NAME}.{uuid.uuid4().hex}.tmp")
    doc = boundaries.model_dump(mode="json", exclude_defaults=False)
    doc["clips"] = dict(sorted(doc["clips"].items()))
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, path)
    return path


def update(dataset: str | os.PathLike, changes: dict[str, ClipBoundary | None], *, num_frames: dict[str, int] | None = None) -> Boundaries:
    """Set (or with None, remove) some clips' boundaries, keeping the others; read-modify-write under the lock.

    Args:
        dataset: the dataset folder.
        changes: clip id -> its new boundary, or None to remove it.
        num_frames: clip id -> frame count, to check each new boundary against its clip.
    """
    dataset = Path(dataset)
    if not dataset.is_dir():
        raise BoundaryError(f"no dataset at {dataset}. Fix: give the dataset folder (--data DS.zarr)")
    for cid, b in changes.items():
        if b is not None and num_frames and cid in num_frames:
            b.check_frames(num_frames[cid], cid)
    with _locked(dataset):
        current = load(dataset)
        clips = dict(current.clips)
        for cid, b in changes.items():
            if b is None:
                clips.pop(cid, None)
            else:
                clips[cid] = b
        new = Boundaries(version=FILE_VERSION, clips=clips)
        _write(dataset, new)
    return new


# ----------------------------------------------------------------------------- proposals from the hand track

THUMB_TIP, INDEX_TIP, WRIST, MIDDLE_MCP = 4, 8, 0, 9


def _smooth(x: np.ndarray, w: int) -> np.ndarray:
    if w <= 1 or len(x) < 3:
        return x.astype(np.float64)
    k = np.ones(w) / w
    pad = np.pad(x.astype(np.float64), (w // 2, w - 1 - w // 2), mode="edge")
    return np.convolve(pad, k, mode="valid")


def _fill(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Linear interpolation over frames without a hand (edges held)."""
    t = np.arange(len(x))
    if valid.sum() == 0:
        return np.zeros_like(x, dtype=np.float64)
    return np.interp(t, t[valid], x[valid])


def propose(keypoints_3d: np.ndarray, valid: np.ndarray, fps: float, *, T_world_camera: np.ndarray | None = None,
            aperture: np.ndarray | None = None) -> tuple[ClipBoundary, dict[str, Any]]:
    """A Therblig boundary proposed from a hand track (PAPER.md section 5).

    Grasp (the start): the earliest minimum of the hand's speed, in the first two thirds of the
    clip, where the aperture is closing. End of use: the release (the aperture opening again by a
    quarter of its range) or, without one, the last speed minimum after the grasp.

    Args:
        keypoints_3d: (T, 21, 3) hand keypoints, metres, camera frame.
        valid: (T,) a hand was found.
        fps: frames per second.
        T_world_camera: (T, 4, 4) camera poses, so that head motion is not hand motion; None: camera frame.
        aperture: (T,) grip opening (metres); None: the thumb-index tip distance.

    Returns:
        The proposed boundary (origin "proposed", grasp/use/release sub-actions) and the
        signals behind it: {"speed_m_s": (T,), "aperture_m": (T,), "why": str}.
    """
    kp = np.asarray(keypoints_3d, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    T = kp.shape[0]
    if T == 0:
        raise BoundaryError("the clip has no frames. Fix: run the dataset first")
    if valid.sum() < 3:
        b = ClipBoundary(start=0, end=T - 1, origin="proposed", note=f"only {int(valid.sum())} frames with a hand: the whole clip")
        return b, {"speed_m_s": np.zeros(T), "aperture_m": np.zeros(T), "why": b.note}
    p = 0.5 * (kp[:, WRIST] + kp[:, MIDDLE_MCP])  # palm centre
    if T_world_camera is not None:
        p = np.einsum("tij,tj->ti", np.asarray(T_world_camera, dtype=np.float64), np.c_[p, np.ones(T)])[:, :3]
    p = np.stack([_fill(p[:, i], valid) for i in range(3)], axis=1)
    ap = np.asarray(aperture, dtype=np.float64) if aperture is not None else np.linalg.norm(kp[:, THUMB_TIP] - kp[:, INDEX_TIP], axis=1)
    ap = _fill(ap, valid)
    w = max(1, int(round(0.1 * fps)))
    p = np.stack([_smooth(p[:, i], w) for i in range(3)], axis=1)
    speed = np.r_[0.0, np.linalg.norm(np.diff(p, axis=0), axis=1) * fps]
    speed[0] = speed[1] if T > 1 else 0.0
    speed = _smooth(speed, w)
    ap = _smooth(ap, w)
    d_ap = np.r_[0.0, np.diff(ap)]
    closing = _smooth(d_ap, max(w, 2)) < 0
    interior = np.arange(1, T - 1)
    minima = interior[(speed[interior] <= speed[interior - 1]) & (speed[interior] <= speed[interior + 1])]
    first, last = int(np.flatnonzero(valid)[0]), int(np.flatnonzero(valid)[-1])
    grasp_cands = [int(t) for t in minima if first <= t <= first + 2 * (last - first) // 3 and closing[max(t - w, 0):t + w + 1].any()]
    why = []
    if grasp_cands:
        start = grasp_cands[0]
        why.append(f"grasp at the speed minimum {start} with the aperture closing")
    else:
        start = first
        why.append(f"no closing speed minimum: start at the first hand frame {start}")
    span = max(ap.max() - ap.min(), 1e-6)
    release = None
    low = start + int(np.argmin(ap[start:last + 1])) if last > start else start
    for t in range(low + 1, last + 1):
        if ap[t] - ap[low] > 0.25 * span:
            release = t
            break
    if release is not None:
        end = max(start, release - 1)
        why.append(f"release at {release} (aperture opening)")
    else:
        later = [int(t) for t in minima if start + w < t <= last]
        end = later[-1] if later else last
        why.append(f"end of use at the speed minimum {end}" if later else f"end at the last hand frame {end}")
    g_end = min(end, start + w)
    subs = [SubAction(name="grasp", start=start, end=g_end)]
    if end > g_end:
        subs.append(SubAction(name="use", start=g_end + 1, end=end))
    if release is not None:
        subs.append(SubAction(name="release", start=release, end=min(last, release + w)))
    b = ClipBoundary(start=start, end=end, origin="proposed", sub_actions=subs, note="; ".join(why))
    return b, {"speed_m_s": speed, "aperture_m": ap, "why": b.note}
