"""Dask worker preload: `dask worker tcp://HOST:PORT --preload embodiswap.flows.dask_preload`.

A worker process pays, on its first task, for importing torch, PyBullet, OpenCV and the step
modules and for loading the run's robot and building its kinematic chain (about 5 s here: the
robot's URDF 1.9 s, its torch chain 1.7 s, the imports 1.3 s). An operator starts workers once
and runs many datasets on them; with this preload that cost moves to the worker's start, where
it is paid once, in parallel, before any run. Workers keep their robots (`robot_for` caches per
process), so a later run with the same robot finds it loaded.

Which robots are warmed: `EMBODISWAP_PRELOAD_ROBOTS` (comma-separated built-in names or URDF
paths; default the pipeline's default robot, "" for none). A robot that fails to load is
reported in the worker's log and skipped: the run that needs it gives the clear error.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
import time

HEAVY_MODULES = ("numpy", "torch", "pybullet", "cv2", "zarr", "pytorch_kinematics",
                 # what a task's pickle names: Prefect's task engine, prefect-dask's wrapper, the clip task
                 "prefect.task_engine", "prefect_dask", "prefect_dask.client", "embodiswap.flows.pipeline",
                 "embodiswap.flows.commands.run")  # (the run's robot check, done on a worker)

log = logging.getLogger("embodiswap.dask_preload")


def warm(robots: list[str] | None = None) -> dict[str, float]:
    """Import what the steps need and load (and cache) the given robots; seconds per part."""
    times: dict[str, float] = {}
    t = time.perf_counter()
    for name in HEAVY_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:
            pass
    from embodiswap.tasks.dag import STEP_NAMES, step_module

    for step in STEP_NAMES:
        step_module(step)
    times["imports"] = time.perf_counter() - t
    if robots is None:
        from embodiswap.tasks.settings import PipelineSettings

        robots = [r for r in os.environ.get("EMBODISWAP_PRELOAD_ROBOTS", PipelineSettings().robot).split(",") if r.strip()]
    from embodiswap.tasks.robot_io import robot_for

    for name in robots:
        t = time.perf_counter()
        try:
            robot = robot_for(name.strip())
            robot.chain  # the torch kinematic chain is built on first use
        except Exception as exc:  # noqa: BLE001 - a worker must start even if a robot is broken
            log.warning("embodiswap preload: robot %r not loaded (%s); a run that uses it will say why", name, exc)
            continue
        times[f"robot {name}"] = time.perf_counter() - t
    return times


def dask_setup(worker=None) -> None:
    """Dask's preload hook, run once when the worker process starts."""
    times = warm()
    print("embodiswap preload: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()), file=sys.stderr, flush=True)
