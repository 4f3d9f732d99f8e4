"""The benchmarks' plain step loop: the pipeline's step functions called one after another on
a dataset's clips, with no orchestration (what `bench_flow` compares the flow against and what
`bench_robots` uses to prepare clips up to a step)."""

from __future__ import annotations

import time

from embodiswap.storage.dataset import Dataset
from embodiswap.tasks.base import StepJob, run_step
from embodiswap.tasks.dag import STEP_NAMES, clip_keys, step_module
from embodiswap.tasks.settings import PipelineSettings


def run_steps(path, settings: PipelineSettings, last: str | None = None) -> float:
    """Run every step (up to and including `last`, if given) on every clip of the dataset at
    `path`, each clip's steps in the DAG's order, under the run's cache keys; seconds taken."""
    steps = STEP_NAMES if last is None else STEP_NAMES[: STEP_NAMES.index(last) + 1]
    ds = Dataset.open(path)
    dump = settings.model_dump(mode="json")
    t0 = time.perf_counter()
    for cid in ds.clip_ids():
        keys = clip_keys(ds.clip(cid).attrs["content_hash"], settings)
        for step in steps:
            mod = step_module(step)
            job = StepJob(dataset=str(path), clip_id=cid, step=step, key=keys[step], settings=dump, source={"kind": "dataset"})
            run_step(job, mod.compute, mod.OUTPUTS)
    return time.perf_counter() - t0
