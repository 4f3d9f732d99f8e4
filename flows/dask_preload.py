"""Dask preload: `dask worker tcp://HOST:PORT --preload embodiswap.flows.dask_preload`, and the same
`--preload` for `dask scheduler`.

A worker process pays, on its first task, for importing torch, PyBullet, OpenCV and the step
modules and for loading the run's robot and building its kinematic chain (about 5 s here: the
robot's URDF 1.9 s, its torch chain 1.7 s, the imports 1.3 s). An operator starts workers once
and runs many datasets on them; with this preload that cost moves to the worker's start, where
it is paid once, in parallel, before any run. Workers keep their robots (`robot_for` caches per
process), so a later run with the same robot finds it loaded.

The scheduler unpickles every task graph it is sent, so the first task of a run made it import
Prefect, prefect-dask and the pipeline (2-3 s here, while every worker waited); on a scheduler this
preload imports just those (`SCHEDULER_MODULES`), no torch and no robot.

A worker started by a nanny (`dask worker`'s default) inherits MALLOC_TRIM_THRESHOLD_=65536 from
Dask's `distributed.nanny.pre-spawn-environ`. Setting any of glibc's thresholds switches off its
dynamic mmap threshold, so every array over 128 KiB (a 320x240 frame is 230 KB) is a fresh mmap:
each step's frames page-fault in again (a clip on a preloaded worker: 1.05 M page faults and
3.8-5.0 s of system time against 0.21 M and 1.4-1.9 s, 15-25 % of the CPU). The worker's preload
(`heap_for_frames`) moves the mmap threshold to 32 MiB (glibc's own dynamic ceiling) and the trim
threshold to 64 MiB: frame-sized arrays reuse the heap, what a worker keeps beyond its live
arrays is bounded by 64 MiB, and clip-sized arrays are still mmapped and returned when freed.
`EMBODISWAP_WORKER_MALLOC=dask` keeps Dask's setting.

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

SCHEDULER_MODULES = ("prefect.task_engine", "prefect_dask.client", "embodiswap.flows.pipeline",
                     "embodiswap.flows.commands.run")
"""What a run's tasks name in their pickles: Prefect's task engine, prefect-dask's wrapper, the clip
task (`flows.pipeline`) and the run's robot check (`flows.commands.run`)."""
HEAVY_MODULES = ("numpy", "torch", "pybullet", "cv2", "zarr", "pytorch_kinematics", *SCHEDULER_MODULES)

log = logging.getLogger("embodiswap.dask_preload")


def warm(robots: list[str] | None = None) -> dict[str, float]:
    """Import what the steps need and load (and cache) the given robots; seconds per part."""
    times: dict[str, float] = {}
    t = time.perf_counter()
    import_modules(HEAVY_MODULES)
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


MMAP_THRESHOLD_BYTES = 32 << 20
TRIM_THRESHOLD_BYTES = 64 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


def heap_for_frames() -> bool:
    """Undo, for this process, the per-array mmap that Dask's MALLOC_TRIM_THRESHOLD_ causes (see
    the module's docstring); True if glibc took the new thresholds. Does nothing where the
    variable is unset, on a C library other than glibc, or with EMBODISWAP_WORKER_MALLOC=dask."""
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or os.environ.get("EMBODISWAP_WORKER_MALLOC") == "dask":
        return False
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl, macOS): the variable means nothing there either
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))


def import_modules(names: tuple[str, ...]) -> float:
    """Import what can be imported of ``names``; the seconds it took."""
    t = time.perf_counter()
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError:
            pass
    return time.perf_counter() - t


def dask_setup(server=None) -> None:
    """Dask's preload hook, run once when the worker (or scheduler) process starts."""
    from distributed import Scheduler

    if isinstance(server, Scheduler):
        print(f"embodiswap preload (scheduler): imports {import_modules(SCHEDULER_MODULES):.1f} s", file=sys.stderr, flush=True)
        return
    heap = heap_for_frames()
    times = warm()
    print("embodiswap preload: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items())
          + (", heap thresholds for frames set" if heap else ""), file=sys.stderr, flush=True)
