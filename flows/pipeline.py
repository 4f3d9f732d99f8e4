"""The EmbodiSwap dataset flow: a per-clip DAG of cached steps, mapped over every clip.

`process_clip` submits one clip's steps to the flow's task runner, each step waiting on its
upstream steps, so clips run side by side and a slow step of one clip never holds back
another. `clip_flow` runs that DAG for a single clip as its own Prefect flow; `dataset_flow`
does it for every clip of a dataset at once. Steps whose completion marker already holds their
key are not recomputed; failures stay on their clip.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from prefect import flow

from embodiswap.storage import boundaries
from embodiswap.storage.dataset import ClipAttrs, Dataset, DatasetError
from embodiswap.tasks.base import StepJob
from embodiswap.tasks.dag import STEP_NAMES, clip_keys, step_module
from embodiswap.tasks.ingest import source_hash
from embodiswap.tasks.settings import PipelineSettings


def prepare_clip(ds: Dataset, clip_id: str, source: dict[str, Any], attrs: ClipAttrs | None) -> str:
    """Create the clip's group if it is new; return its content hash."""
    if not ds.has_clip(clip_id):
        if attrs is None:
            raise ValueError(f"clip {clip_id} is not in {ds.path} and no attributes were given to create it")
        ds.create_clip(clip_id, attrs)
    clip = ds.clip(clip_id)
    h = source_hash(source, clip.attrs)
    if clip.attrs.get("content_hash") != h:
        clip.update_attrs(content_hash=h)
    return h


def process_clip(ds: Dataset, clip_id: str, source: dict[str, Any], settings: PipelineSettings,
                 steps: tuple[str, ...] = STEP_NAMES) -> dict[str, Any]:
    """Submit one clip's DAG to the running flow's task runner.

    Returns a dict step -> (future, cached_before) where cached_before says whether the
    step's marker already held its key when it was submitted.
    """
    clip = ds.clip(clip_id)
    b = boundaries.clip_boundary(ds.path, clip_id)
    boundary = b.key_part() if b is not None else None
    keys = clip_keys(clip.attrs["content_hash"], settings, boundary)
    markers = clip.steps()
    dump = settings.model_dump(mode="json")
    futures: dict[str, Any] = {}
    for step in steps:
        mod = step_module(step)
        marker = markers.get(step)
        done = marker is not None and marker.status == "done" and marker.key == keys[step]
        task = mod.task if done else mod.task.with_options(refresh_cache=True)
        job = StepJob(dataset=str(ds.path), clip_id=clip_id, step=step, key=keys[step], settings=dump,
                      source=source if step == "ingest" else ({"boundary": boundary} if step == "labels" and boundary else {}))
        ups = [futures[u][0] for u in mod.UPSTREAM if u in futures]
        futures[step] = (task.submit(job, *ups), done)
    return futures


def _collect(ds: Dataset, submitted: dict[str, dict[str, Any]], on_done: Callable[[], None] | None) -> dict[str, Any]:
    """Wait for every future; count what ran and what came from the cache."""
    ran = cached = 0
    errors: list[dict[str, str]] = []  # failures the clips' markers could not record (disk full, a lost worker)
    for clip_id, futures in submitted.items():
        for step, (fut, done_before) in futures.items():
            fut.wait()
            state = fut.state
            if state.is_failed() or state.is_crashed():
                exc = fut.result(raise_on_failure=False)
                if isinstance(exc, BaseException) and not getattr(exc, "recorded", False):
                    errors.append({"clip": clip_id, "step": step, "error": f"{type(exc).__name__}: {exc}"[:500]})
            if state.is_completed():
                hit = done_before or state.name == "Cached"
                if not hit:
                    try:
                        hit = bool(fut.result().cached)
                    except Exception:  # pragma: no cover - a completed future always has its result
                        hit = False
                cached += hit
                ran += not hit
            if on_done:
                on_done()
    return {"steps_ran": ran, "steps_cached": cached, "errors": errors}


def summarize(ds: Dataset, clip_ids: list[str] | None = None) -> dict[str, Any]:
    """Per-clip and per-step states, read from the clips' markers (the truth, not the run)."""
    clips = {}
    per_step: dict[str, dict[str, int]] = {s: {"done": 0, "failed": 0, "pending": 0} for s in STEP_NAMES}
    states = {"done": 0, "failed": 0, "partial": 0}
    for cid in clip_ids or ds.clip_ids():
        clip = ds.clip(cid)
        try:
            markers = clip.steps()
        except DatasetError as exc:  # its zarr.json cannot be read: the clip is reported, the others go on
            per_step["ingest"]["failed"] += 1
            states["failed"] += 1
            clips[cid] = {"state": "failed", "action": None, "failed_step": "ingest", "reason": str(exc)[:300],
                          "steps": {s: {"status": "failed" if s == "ingest" else "pending", "seconds": 0.0, "reason": ""}
                                    for s in STEP_NAMES},
                          "hand_detection_rate": None, "quality": None}
            continue
        steps = {}
        failed = None
        for s in STEP_NAMES:
            m = markers.get(s)
            st = m.status if m is not None and m.status in ("done", "failed") else "pending"
            per_step[s][st] += 1
            steps[s] = {"status": st, "seconds": round(m.seconds, 3) if m else 0.0, "reason": m.reason if m else ""}
            if st == "failed" and failed is None:
                failed = (s, m.reason)
        state = "failed" if failed else ("done" if all(v["status"] == "done" for v in steps.values()) else "partial")
        states[state] += 1
        attrs = clip.attrs
        clips[cid] = {
            "state": state, "action": attrs.get("action"), "steps": steps,
            "failed_step": failed[0] if failed else None, "reason": failed[1] if failed else "",
            "hand_detection_rate": attrs.get("hands_detection_rate"),
            "quality": attrs.get("quality"),
        }
    return {"dataset": str(ds.path), "clips": clips, "clip_states": states, "per_step": per_step}


@flow(name="embodiswap-clip", log_prints=False)
def clip_flow(dataset: str, clip_id: str, source: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
    """Run the DAG of one clip already in the dataset (its group must exist)."""
    ds = Dataset.open(dataset)
    s = PipelineSettings.model_validate(settings)
    prepare_clip(ds, clip_id, source, None)
    counts = _collect(ds, {clip_id: process_clip(ds, clip_id, source, s)}, None)
    return {**summarize(ds, [clip_id]), **counts}


@flow(name="embodiswap-dataset", log_prints=False)
def dataset_flow(dataset: str, clips: list[dict[str, Any]], settings: dict[str, Any],
                 only_failed: bool = False) -> dict[str, Any]:
    """Run every clip's DAG; failures stay on their clip and the others finish.

    Args:
        dataset: path of the Zarr dataset (created if new).
        clips: one entry per clip: {"clip_id", "source": {...}, "attrs": ClipAttrs dict or None}.
        settings: PipelineSettings as a dict.
        only_failed: retry only clips that have a failed step.
    """
    t0 = time.perf_counter()
    s = PipelineSettings.model_validate(settings)
    ds = Dataset.create(dataset, attrs={"robot": s.robot})
    ds.update_attrs(pipeline=settings)
    submitted = {}
    for entry in clips:
        cid = entry["clip_id"]
        attrs = ClipAttrs.model_validate(entry["attrs"]) if entry.get("attrs") else None
        try:
            prepare_clip(ds, cid, entry["source"], attrs)
            if only_failed and not any(m.status == "failed" for m in ds.clip(cid).steps().values()):
                continue
            submitted[cid] = process_clip(ds, cid, entry["source"], s)
        except DatasetError:  # a damaged clip (unreadable zarr.json): summarize reports it, the others run
            continue
    progress = _Progress(sum(len(f) for f in submitted.values()))
    counts = _collect(ds, submitted, progress.advance)
    progress.close()
    return {**summarize(ds, [e["clip_id"] for e in clips]), **counts, "seconds": round(time.perf_counter() - t0, 3)}


class _Progress:
    """A rich progress bar over the steps of the run (quiet when not on a terminal)."""

    def __init__(self, total: int) -> None:
        import sys

        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self._p = Progress(TextColumn("steps"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                           disable=not sys.stderr.isatty(), transient=False)
        self._p.start()
        self._t = self._p.add_task("steps", total=total)

    def advance(self) -> None:
        self._p.advance(self._t)

    def close(self) -> None:
        self._p.stop()
