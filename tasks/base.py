"""The machinery every pipeline step shares: cache keys, completion markers, failure records.

A step is a function `compute(ctx) -> dict | None` that reads its inputs through `storage`,
calls a backend or a pure function and writes its arrays. `run_step` wraps it:

1. If the clip's marker for the step holds the job's key with status "done", nothing runs
   (the step is done: the marker, not the presence of chunks, says so).
2. Otherwise the step's old arrays are removed, `compute` runs, and only after all its arrays
   are written is the marker set, so a crash mid-step leaves the step not done, never half done.
3. An exception is recorded on the clip (step, type, message, traceback digest, one-line
   reason) and re-raised as `StepFailed`, so the flow marks that clip failed and goes on.

`make_task` turns a step into a Prefect task whose cache key is the step key and whose result
is a small JSON reference (`StepRef`), never the arrays.
"""

from __future__ import annotations

import hashlib
import json
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel

from embodiswap.models.protocols import ClipFrames
from embodiswap.storage.dataset import Clip, DamagedArrayError, Dataset, DatasetError, StepMarker, describe_error
from embodiswap.tasks.settings import PipelineSettings

# Bump a step's version when its code changes what it writes: its key, and its dependents', change.
CODE_VERSION = "0.1"


class StepJob(BaseModel):
    """What a task needs to run one step on one clip (small, JSON)."""

    dataset: str
    clip_id: str
    step: str
    key: str
    settings: dict[str, Any]
    source: dict[str, Any] = {}


class StepRef(BaseModel):
    """What a task returns: where its outputs are, never the arrays themselves."""

    dataset: str
    clip_id: str
    step: str
    key: str
    status: Literal["done", "failed"]
    arrays: dict[str, list[int]] = {}
    seconds: float = 0.0
    cached: bool = False
    reason: str = ""


class StepFailed(RuntimeError):
    """A step failed on a clip; the message names the clip, the step and the reason.

    Attributes:
        recorded: whether the failure is in the clip's marker (False when writing the marker
            failed too, e.g. the disk is full): the flow then reports it itself.
    """

    def __init__(self, message: str, recorded: bool = True) -> None:
        super().__init__(message, recorded)  # both in args, so the exception survives pickling (Dask)

    @property
    def recorded(self) -> bool:
        return bool(self.args[1]) if len(self.args) > 1 else True

    def __str__(self) -> str:
        return str(self.args[0])


def canonical_hash(obj: Any) -> str:
    """sha256 of the canonical JSON of `obj` (sorted keys), hex, 24 characters."""
    blob = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:24]


def step_key(step: str, version: str, clip_hash: str, upstream: Mapping[str, str], settings: Any) -> str:
    """The cache key of a step: its code version, the clip's content, its upstream keys and settings."""
    return f"{step}-" + canonical_hash(
        {"step": step, "code": f"{CODE_VERSION}/{version}", "clip": clip_hash, "up": dict(upstream), "settings": settings}
    )


def is_per_frame(clip: Clip, name: str) -> bool:
    """True for a time-first array of the clip (its first axis is the clip's frames): the
    table's families whose first axis is T, and unknown names whose first axis has T entries."""
    from embodiswap.storage import schema

    fam = schema.family(name)
    if fam is not None:
        return bool(fam.shape) and fam.shape[0] == "T"
    shape = clip.array_info(name)["shape"]
    return bool(shape) and shape[0] == clip.info.num_frames


class LazyArrays(Mapping):
    """A read-only mapping of a clip's arrays under a prefix, read from storage on first access.

    With ``frames`` (a slice of the clip's frames), time-first arrays are read for those frames
    only (arrays that are not per frame, e.g. a target point, whole): the annotations of one
    chunk of the clip.
    """

    def __init__(self, clip: Clip, prefix: str, frames: slice | None = None) -> None:
        self._clip, self._prefix, self._frames = clip, prefix.rstrip("/") + "/", frames
        self._names = [n[len(self._prefix):] for n in clip.array_names() if n.startswith(self._prefix)]
        self._cache: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._names:
            raise KeyError(name)
        if name not in self._cache:
            full = self._prefix + name
            sel = self._frames if self._frames is not None and is_per_frame(self._clip, full) else None
            self._cache[name] = self._clip.read_array(full, frames=sel)
        return self._cache[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


@dataclass
class StepContext:
    """What `compute` gets: the clip, the settings and the job."""

    clip: Clip
    settings: PipelineSettings
    job: StepJob

    @property
    def frames(self) -> ClipFrames:
        """The clip's source frames, intrinsics and ground truth for backends: `lazy_frames`
        (read frame by frame as a backend goes; a step reads chunks with `frames_of`)."""
        return self.lazy_frames

    @property
    def num_frames(self) -> int:
        """T, the clip's frame count."""
        return int(self.clip.info.num_frames)

    @property
    def chunk_frames(self) -> int:
        """Frames a step handles at a time (`pipeline.chunk_frames`, part of no cache key)."""
        return int(self.settings.pipeline.chunk_frames)

    def chunks(self) -> list[slice]:
        """The clip's frames in consecutive slices of `chunk_frames` (the last may be shorter)."""
        T, n = self.num_frames, self.chunk_frames
        return [slice(a, min(a + n, T)) for a in range(0, T, n)]

    def frames_of(self, sel: slice) -> ClipFrames:
        """The source frames ``sel`` of the clip with their ground truth, for a backend that
        treats every frame on its own (the chunk's own `ClipFrames`)."""
        info = self.clip.info
        return ClipFrames(
            clip_id=self.clip.id,
            rgb=self.clip.read_array("source/rgb", frames=sel),
            K=np.asarray(info.K, dtype=np.float64),
            fps=float(info.fps),
            hand=None if info.extra.get("hand_requested") == "auto" else info.hand,
            annotations=LazyArrays(self.clip, "annotations", frames=sel),
        )

    @cached_property
    def lazy_frames(self) -> ClipFrames:
        """The whole clip's `ClipFrames` with ``rgb`` read frame by frame from storage as the
        backend indexes or iterates it (`Clip.frames`), for a backend that tracks over the
        clip: it sees every frame while one storage chunk at a time is in memory."""
        info = self.clip.info
        return ClipFrames(
            clip_id=self.clip.id,
            rgb=self.clip.frames("source/rgb"),  # type: ignore[arg-type]  (array-like: shape, [t], iteration)
            K=np.asarray(info.K, dtype=np.float64),
            fps=float(info.fps),
            hand=None if info.extra.get("hand_requested") == "auto" else info.hand,
            annotations=LazyArrays(self.clip, "annotations"),
        )

    def read(self, name: str, frames: slice | None = None) -> np.ndarray:
        """One array of the clip, e.g. "hands/keypoints_3d" (``frames``: only those frames)."""
        return self.clip.read_array(name, frames=frames)

    def write(self, name: str, data: np.ndarray) -> None:
        """Write one array of this step (its name must start with the step's group)."""
        self.clip.write_array(name, data)

    def writer(self, name: str, frame_shape: tuple[int, ...], dtype: Any):
        """A chunk-by-chunk writer of a time-first array of this step, (T, *frame_shape)
        (`Clip.array_writer`): append the chunks in frame order inside ``with``."""
        return self.clip.array_writer(name, (self.num_frames, *frame_shape), dtype)


def one_line(exc: BaseException) -> str:
    """A one-line reason for a failure: the exception type and the first line of its message."""
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {msg}"[:300]


def writer_step(array: str) -> str:
    """The step that writes an array of a clip: ``source/`` and ``annotations/`` come from
    ingest, every other group from the step whose OUTPUTS it is (``composite`` -> blend)."""
    from embodiswap.tasks.dag import STEP_NAMES, step_module

    group = array.split("/", 1)[0]
    if group in ("source", "annotations"):
        return "ingest"
    for step in STEP_NAMES:
        if getattr(step_module(step), "OUTPUTS", "") == group:
            return step
    return group


def failure_reason(exc: BaseException, clip: Clip, step: str, previous: StepMarker | None, key: str) -> tuple[str, dict | None]:
    """The one-line reason to record for a failed step, and the earlier error to keep (or None).

    - A damaged input chunk names the array, the chunk and the repair (the step that rewrites it).
    - An input array that is missing because an upstream step failed says so, with that reason.
    - A step that failed before with the same key (same inputs, settings and code) keeps its
      first reason: a rerun that fails again, often for a derived cause, does not overwrite it.
    """
    if previous is not None and previous.status == "failed" and previous.key == key and previous.reason:
        return previous.reason, previous.error
    if isinstance(exc, DamagedArrayError):
        writer = writer_step(exc.array)
        where = f"chunk {exc.chunk} " if exc.chunk else ""
        return (f"input {exc.array} is damaged ({where}{exc.problem}); fix: embodiswap run --out {exc.dataset} --repair "
                f"(recomputes step {writer})")[:300], None
    if isinstance(exc, DatasetError) and "has no array" in str(exc):
        from embodiswap.tasks.dag import ancestors

        markers = clip.steps()
        for u in ancestors(step):
            m = markers.get(u)
            if m is not None and m.status == "failed":
                return f"upstream step {u} failed: {m.reason}"[:300], None
    return one_line(exc), None


@lru_cache(maxsize=1)
def _ik_and_upstream() -> frozenset[str]:
    """The ik step and every step it depends on: when one of them computes, ik's key has changed
    and ik will compute too."""
    from embodiswap.tasks.dag import ancestors

    return frozenset({"ik", *ancestors("ik")})


def run_step(job: StepJob, compute: Callable[[StepContext], dict | None], outputs: str) -> StepRef:
    """Run `compute` for one clip unless its marker already holds `job.key`.

    Args:
        job: the step job (dataset path, clip, step, key, settings).
        compute: writes the step's arrays; may return extra clip attributes to record.
        outputs: the group the step writes (removed before recomputing, so no stale array survives).
    """
    clip = Dataset.open(job.dataset).clip(job.clip_id)
    marker = clip.step(job.step)
    if marker is not None and marker.status == "done" and marker.key == job.key:
        return StepRef(dataset=job.dataset, clip_id=job.clip_id, step=job.step, key=job.key, status="done",
                       arrays=_shapes(clip, outputs), seconds=marker.seconds, cached=True)
    clip.clear_step(job.step)
    if outputs:
        clip.delete(outputs)
    t0 = time.perf_counter()
    try:
        ctx = StepContext(clip=clip, settings=PipelineSettings.model_validate(job.settings), job=job)
        if job.step in _ik_and_upstream():  # ik will run: its kinematics load beside this step
            from embodiswap.tasks.robot_io import warm_once

            warm_once(ctx.settings.robot)
        extra = compute(ctx) or {}
        if extra:
            clip.update_attrs(**extra)
    except Exception as exc:
        seconds = time.perf_counter() - t0
        reason, first_error = failure_reason(exc, clip, job.step, marker, job.key)
        error = {**describe_error(exc), "traceback_tail": traceback.format_exc()[-2000:]}
        error["message"] = error["message"][:2000]
        if first_error is not None:  # the first failure's record stays; this one is noted beside it
            error = {**first_error, "latest": {k: error[k] for k in ("type", "message", "where")},
                     "repeats": int(first_error.get("repeats", 1)) + 1}
        try:
            clip.mark_step(job.step, key=job.key, status="failed", reason=reason, seconds=seconds, error=error)
        except (OSError, DatasetError) as record_exc:  # the disk is full, the store is damaged: say both
            raise StepFailed(f"clip {job.clip_id}: step {job.step} failed: {reason} (and the failure could not be "
                             f"recorded on the clip: {one_line(record_exc)})", recorded=False) from exc
        raise StepFailed(f"clip {job.clip_id}: step {job.step} failed: {reason}") from exc
    seconds = time.perf_counter() - t0
    try:
        clip.mark_step(job.step, key=job.key, status="done", seconds=seconds)
    except (OSError, DatasetError) as exc:  # its arrays are written, its marker is not: it is redone next time
        raise StepFailed(f"clip {job.clip_id}: step {job.step} could not record that it is done: {one_line(exc)}",
                         recorded=False) from exc
    return StepRef(dataset=job.dataset, clip_id=job.clip_id, step=job.step, key=job.key, status="done",
                   arrays=_shapes(clip, outputs), seconds=seconds)


def _shapes(clip: Clip, prefix: str) -> dict[str, list[int]]:
    if not prefix:
        return {}
    out = {}
    for name in clip.array_names():
        if name.startswith(prefix.rstrip("/") + "/"):
            out[name] = list(clip.array_info(name)["shape"])
    return out


def _job_key(_ctx: Any, inputs: dict[str, Any]) -> str:
    """Prefect's cache key: the step key (content-addressed) in this dataset."""
    job = inputs["job"]
    job = job if isinstance(job, StepJob) else StepJob.model_validate(job)
    return f"{job.key}-{canonical_hash(job.dataset)[:8]}"


def make_task(step: str, compute: Callable[[StepContext], dict | None], outputs: str):
    """The Prefect task of a step: keyed by the step key, returning a JSON `StepRef`.

    Upstream references are taken as arguments only so that Prefect orders the DAG; the step
    reads its inputs from storage.
    """
    from prefect import task

    def fn(job: StepJob, *upstream: StepRef) -> StepRef:
        return run_step(job, compute, outputs)

    fn.__name__ = fn.__qualname__ = f"{step}_step"
    return task(
        fn,
        name=step,
        cache_key_fn=_job_key,
        persist_result=True,
        result_serializer="json",
        task_run_name=lambda: _run_name(step),
    )


def _run_name(step: str) -> str:
    from prefect.runtime import task_run

    job = task_run.parameters.get("job")
    clip_id = job.clip_id if isinstance(job, StepJob) else (job or {}).get("clip_id", "?")
    return f"{step}[{clip_id}]"
