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
