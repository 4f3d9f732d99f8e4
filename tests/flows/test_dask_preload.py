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
