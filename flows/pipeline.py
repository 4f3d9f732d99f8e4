"""The EmbodiSwap dataset flow: a per-clip DAG of cached steps, mapped over every clip.

`process_clip` submits one clip's steps to the flow's task runner, each step waiting on its
upstream steps, so clips run side by side and a slow step of one clip never holds back
another. `clip_flow` runs that DAG for a single clip as its own Prefect flow; `dataset_flow`
does it for every clip of a dataset at once. Steps whose completion marker already holds their
key are not recomputed; failures stay on their clip.

With ``clip_tasks`` (the Dask runner) the unit sent to a worker is a clip, not a step: one
`clip_task` per clip runs `run_clip` on the worker, which runs the clip's steps there in DAG
order, each still its own Prefect task run (nested under the clip's, same cache keys, same
markers, same failure records), so the UI shows every step while the per-task Dask round trip,
context hydration and scheduling (about 0.1 s a step) are paid once per clip.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from prefect import flow, task
from prefect.cache_policies import NO_CACHE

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


def clip_jobs(ds: Dataset, clip_id: str, source: dict[str, Any], settings: PipelineSettings,
              steps: tuple[str, ...] = STEP_NAMES) -> list[tuple[str, Any, StepJob, bool]]:
    """Each step of a clip, in DAG order: (step, its Prefect task, its job, done before).

    The task refreshes Prefect's cache unless the clip's marker already holds the step's key
    (``done before``); the markers are read now, so a clip retried on another worker sees
    what the first attempt finished.
    """
    clip = ds.clip(clip_id)
    b = boundaries.clip_boundary(ds.path, clip_id)
    boundary = b.key_part() if b is not None else None
    keys = clip_keys(clip.attrs["content_hash"], settings, boundary)
    markers = clip.steps()
    dump = settings.model_dump(mode="json")
    out = []
    for step in steps:
        mod = step_module(step)
        marker = markers.get(step)
        done = marker is not None and marker.status == "done" and marker.key == keys[step]
        task_ = mod.task if done else mod.task.with_options(refresh_cache=True)
        job = StepJob(dataset=str(ds.path), clip_id=clip_id, step=step, key=keys[step], settings=dump,
                      source=source if step == "ingest" else ({"boundary": boundary} if step == "labels" and boundary else {}))
        out.append((step, task_, job, done))
    return out


def process_clip(ds: Dataset, clip_id: str, source: dict[str, Any], settings: PipelineSettings,
                 steps: tuple[str, ...] = STEP_NAMES) -> dict[str, Any]:
    """Submit one clip's DAG to the running flow's task runner.

    Returns a dict step -> (future, cached_before) where cached_before says whether the
    step's marker already held its key when it was submitted.
    """
    futures: dict[str, Any] = {}
    for step, task_, job, done in clip_jobs(ds, clip_id, source, settings, steps):
        ups = [futures[u][0] for u in step_module(step).UPSTREAM if u in futures]
        futures[step] = (task_.submit(job, *ups), done)
    return futures


def _unrecorded(exc: Any) -> str | None:
    """The error to report for a failed step whose clip marker could not record it (disk full,
    a lost worker), or None when the clip's marker has it."""
    if isinstance(exc, BaseException) and not getattr(exc, "recorded", False):
        return _error_text(exc)
    return None


def _error_text(exc: BaseException) -> str:
    """An error as the run's summary reports it."""
    return f"{type(exc).__name__}: {exc}"[:500]


def run_clip(dataset: str, clip_id: str, source: dict[str, Any], settings: dict[str, Any],
             steps: list[str] | None = None) -> dict[str, dict[str, Any]]:
    """Run one clip's steps in this process, in DAG order, each as its own Prefect task run.

    A step whose upstream step failed is not run (as Prefect leaves a submitted task whose
    upstream failed); the others go on. Returns step -> {"state": "completed" | "failed" |
    "not_ready", "cached": bool, "error": the unrecorded error or None}.
    """
    ds = Dataset.open(dataset)
    s = PipelineSettings.model_validate(settings)
    refs: dict[str, Any] = {}
    outcomes: dict[str, dict[str, Any]] = {}
    for step, task_, job, done in clip_jobs(ds, clip_id, source, s, tuple(steps or STEP_NAMES)):
        ups = [u for u in step_module(step).UPSTREAM if u in outcomes]
        if any(u not in refs for u in ups):
            outcomes[step] = {"state": "not_ready", "cached": False, "error": None}
            continue
        state = task_(job, *(refs[u] for u in ups), return_state=True)
        if state.is_completed():
            ref = state.result()
            refs[step] = ref
            outcomes[step] = {"state": "completed", "cached": bool(done or state.name == "Cached" or ref.cached),
                              "error": None}
        else:
            outcomes[step] = {"state": "failed", "cached": False,
                              "error": _unrecorded(state.result(raise_on_failure=False))}
    return outcomes


clip_task = task(run_clip, name="clip", task_run_name="clip[{clip_id}]", cache_policy=NO_CACHE, persist_result=False)
"""One clip's steps as one task of the flow's runner (`dataset_flow(clip_tasks=True)`)."""


@dataclass(frozen=True)
class Submitted:
    """One clip's work handed to the runner: its steps, and how to wait for their outcomes
    (step -> {"state", "cached", "error"}, as `run_clip` returns them)."""

    steps: tuple[str, ...]
    outcomes: Callable[[], dict[str, dict[str, Any]]]

    @classmethod
    def steps_of(cls, futures: dict[str, Any]) -> Submitted:
        """From `process_clip`'s step -> (future, cached_before)."""
        return cls(tuple(futures), lambda: {step: _step_outcome(f, done) for step, (f, done) in futures.items()})

    @classmethod
    def clip(cls, ds: Dataset, clip_id: str, future: Any, steps: tuple[str, ...]) -> Submitted:
        """From a clip's `clip_task` future."""
        return cls(steps, lambda: _clip_outcomes(ds, clip_id, future, steps))


def _collect(submitted: dict[str, Submitted], on_done: Callable[[], None] | None) -> dict[str, Any]:
    """Wait for every clip's outcomes; count what ran and what came from the cache."""
    ran = cached = 0
    errors: list[dict[str, str]] = []  # failures the clips' markers could not record (disk full, a lost worker)
    for clip_id, work in submitted.items():
        for step, o in work.outcomes().items():
            if o["error"]:
                errors.append({"clip": clip_id, "step": step, "error": o["error"]})
            if o["state"] == "completed":
                cached += o["cached"]
                ran += not o["cached"]
            if on_done:
                on_done()
    return {"steps_ran": ran, "steps_cached": cached, "errors": errors}


def _step_outcome(fut: Any, done_before: bool) -> dict[str, Any]:
    """What `run_clip` says of a step, for a step submitted on its own."""
    fut.wait()
    state = fut.state
    if state.is_failed() or state.is_crashed():
        return {"state": "failed", "cached": False, "error": _unrecorded(fut.result(raise_on_failure=False))}
    if not state.is_completed():
        return {"state": "not_ready", "cached": False, "error": None}
    hit = done_before or state.name == "Cached"
    if not hit:
        try:
            hit = bool(fut.result().cached)
        except Exception:  # pragma: no cover - a completed future always has its result
            hit = False
    return {"state": "completed", "cached": hit, "error": None}


def _clip_outcomes(ds: Dataset, clip_id: str, fut: Any, steps: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """The steps' outcomes from a clip's `clip_task` future; a clip task that failed as a whole
    (its worker lost more often than Dask retries, the store unreadable) is reported at the
    clip's first step whose marker is not done."""
    fut.wait()
    state = fut.state
    if state.is_completed():
        return fut.result()
    exc = fut.result(raise_on_failure=False)
    try:
        markers = ds.clip(clip_id).steps()
    except DatasetError:
        markers = {}
    todo = [s for s in steps if markers.get(s) is None or markers[s].status != "done"] or list(steps)
    out = {s: {"state": "not_ready", "cached": False, "error": None} for s in steps}
    out[todo[0]] = {"state": "failed", "cached": False,
                    "error": _error_text(exc) if isinstance(exc, BaseException) else str(state.message)[:500]}
    return out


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
                          "hand_detection_rate": None, "ik_valid_fraction": None, "labels_valid_fraction": None,
                          "quality": None}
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
            # of all frames, as the hands' rate: the robot drawn (IK valid), a label written
            "ik_valid_fraction": attrs.get("ik_valid_fraction"),
            "labels_valid_fraction": attrs.get("labels_valid_fraction"),
            "labels_lookahead_frames": attrs.get("labels_lookahead_frames"), "num_frames": attrs.get("num_frames"),
            "misfit_frames": attrs.get("retarget_depth_misfit_frames"),
            "palm_contradicted_frames": attrs.get("retarget_palm_contradicted_frames"),
            "reach_margin_m": attrs.get("ik_reach_margin_m"),
            "not_wearer_frames": attrs.get("segment_not_wearer_frames"),
            "robot_at_camera_frames": attrs.get("blend_robot_at_camera_frames"),
            "quality": attrs.get("quality"),
        }
    return {"dataset": str(ds.path), "clips": clips, "clip_states": states, "per_step": per_step}


@flow(name="embodiswap-clip", log_prints=False)
def clip_flow(dataset: str, clip_id: str, source: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
    """Run the DAG of one clip already in the dataset (its group must exist)."""
    ds = Dataset.open(dataset)
    s = PipelineSettings.model_validate(settings)
    prepare_clip(ds, clip_id, source, None)
    counts = _collect({clip_id: Submitted.steps_of(process_clip(ds, clip_id, source, s))}, None)
    return {**summarize(ds, [clip_id]), **counts}


@flow(name="embodiswap-dataset", log_prints=False)
def dataset_flow(dataset: str, clips: list[dict[str, Any]], settings: dict[str, Any],
                 only_failed: bool = False, clip_tasks: bool = False) -> dict[str, Any]:
    """Run every clip's DAG; failures stay on their clip and the others finish.

    Args:
        dataset: path of the Zarr dataset (created if new).
        clips: one entry per clip: {"clip_id", "source": {...}, "attrs": ClipAttrs dict or None}.
        settings: PipelineSettings as a dict.
        only_failed: retry only clips that have a failed step.
        clip_tasks: send each clip to the runner as one task (`clip_task`: its steps run one
            after another where it lands, each its own Prefect task run) instead of one task
            per step; for Dask, where a task's round trip costs more than a small step.
    """
    t0 = time.perf_counter()
    s = PipelineSettings.model_validate(settings)
    ds = Dataset.create(dataset, attrs={"robot": s.robot})
    ds.update_attrs(pipeline=settings)
    submitted: dict[str, Submitted] = {}
    for entry in (largest_first(ds, clips) if clip_tasks else clips):
        cid = entry["clip_id"]
        attrs = ClipAttrs.model_validate(entry["attrs"]) if entry.get("attrs") else None
        try:
            prepare_clip(ds, cid, entry["source"], attrs)
            if only_failed and not any(m.status == "failed" for m in ds.clip(cid).steps().values()):
                continue
            if clip_tasks:
                submitted[cid] = Submitted.clip(ds, cid, clip_task.submit(str(ds.path), cid, entry["source"], settings),
                                                STEP_NAMES)
            else:
                submitted[cid] = Submitted.steps_of(process_clip(ds, cid, entry["source"], s))
        except DatasetError:  # a damaged clip (unreadable zarr.json): summarize reports it, the others run
            continue
    progress = _Progress(sum(len(work.steps) for work in submitted.values()))
    counts = _collect(submitted, progress.advance)
    progress.close()
    return {**summarize(ds, [e["clip_id"] for e in clips]), **counts, "seconds": round(time.perf_counter() - t0, 3)}


def largest_first(ds: Dataset, clips: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The clip entries, the most pixels (frames x width x height) first, ties in their order: with a
    clip per task, a long clip started last would run alone at the end while the other workers idle."""

    def pixels(entry: dict[str, Any]) -> int:
        a = entry.get("attrs")
        try:
            if a:
                return int(a["num_frames"]) * int(a["size"][0]) * int(a["size"][1])
            info = ds.clip(entry["clip_id"]).info
            return int(info.num_frames) * int(info.size[0]) * int(info.size[1])
        except (DatasetError, KeyError, TypeError, ValueError):  # a clip not there yet, or damaged: its turn comes
            return 0

    return sorted(clips, key=pixels, reverse=True)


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
