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
