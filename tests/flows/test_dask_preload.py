"""The Dask worker preload warms a worker: steps imported, robots loaded into the per-process cache."""

import logging

from embodiswap.flows import dask_preload
from embodiswap.tasks.robot_io import robot_for


def test_preload_loads_the_robot_into_the_worker_cache(caplog):
    robot_for.cache_clear()
    with caplog.at_level(logging.WARNING, logger="embodiswap.dask_preload"):
        times = dask_preload.warm(["ur10_2f85", "/nonexistent/robot.urdf"])
    assert "imports" in times and "robot ur10_2f85" in times
    assert "robot /nonexistent/robot.urdf" not in times  # skipped, the worker still starts
    assert "not loaded" in caplog.text
    assert robot_for.cache_info().currsize == 1  # the loaded robot is what the steps will get
    hits = robot_for.cache_info().hits
    robot_for("ur10_2f85")
    assert robot_for.cache_info().hits == hits + 1


def test_preload_robots_from_the_environment(monkeypatch):
    monkeypatch.setenv("EMBODISWAP_PRELOAD_ROBOTS", "")
    assert set(dask_preload.warm()) == {"imports"}  # "" warms no robot


def test_on_a_scheduler_the_preload_imports_what_task_pickles_name_and_loads_no_robot():
    import subprocess
    import sys

    code = ("import sys; from distributed import Scheduler; from embodiswap.flows import dask_preload; "
            "dask_preload.dask_setup(object.__new__(Scheduler)); "
            "from embodiswap.tasks.robot_io import robot_for; "
            "print(all(m in sys.modules for m in dask_preload.SCHEDULER_MODULES), 'torch' in sys.modules, "
            "'pybullet' in sys.modules, robot_for.cache_info().currsize)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split() == ["True", "False", "False", "0"]  # the pipeline's modules; no torch, no PyBullet, no robot
    assert "embodiswap preload (scheduler): imports" in p.stderr


_FAULTS = ("import resource, sys, numpy as np; from embodiswap.flows import dask_preload; "
           "took = dask_preload.heap_for_frames(); "
           "[np.ones(1 << 20, np.uint8) for _ in range(5)]; "  # the heap grows to its working size once
           "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt; "
           "[np.ones(1 << 20, np.uint8).sum() for _ in range(200)]; "  # 200 frame-sized arrays, one after another
           "print(took, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)")


def _faults(env: dict[str, str]) -> tuple[str, int]:
    import os
    import subprocess
    import sys

    base = {k: v for k, v in os.environ.items() if k not in ("MALLOC_TRIM_THRESHOLD_", "EMBODISWAP_WORKER_MALLOC")}
    p = subprocess.run([sys.executable, "-c", _FAULTS], capture_output=True, text=True, timeout=120, env={**base, **env})
    assert p.returncode == 0, p.stderr[-2000:]
    took, faults = p.stdout.split()
    return took, int(faults)


def test_a_nanny_worker_reuses_the_heap_for_frame_sized_arrays():
    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536: glibc then maps every 1 MiB array afresh
    # (256 page faults each); the preload's thresholds keep such arrays on the reused heap
    took, dask_faults = _faults({"MALLOC_TRIM_THRESHOLD_": "65536", "EMBODISWAP_WORKER_MALLOC": "dask"})
    assert took == "False" and dask_faults > 200 * 200
    took, faults = _faults({"MALLOC_TRIM_THRESHOLD_": "65536"})
    assert took == "True" and faults < 200 * 20
    took, _ = _faults({})
    assert took == "False"  # not under a nanny: glibc's own dynamic thresholds stay
