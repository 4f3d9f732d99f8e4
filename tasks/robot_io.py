"""The robot of a run, loaded once per process and shared by the robot steps."""

from __future__ import annotations

import atexit
import threading
from functools import lru_cache
from pathlib import Path

from embodiswap.tasks.ingest import file_digest


@lru_cache(maxsize=8)
def robot_for(name_or_urdf: str):
    """The loaded robot (built-in name or URDF path), cached per process."""
    from embodiswap.robots.robot import load_robot

    return load_robot(name_or_urdf)


def robot_identity(name_or_urdf: str) -> str:
    """What a step's cache key records of the robot: a URDF's bytes, or a built-in robot's name (a
    spec file's name) with the bytes of its robot.json (calibration: tool link, hand-to-tool
    transform, gripper curve) and URDF, so a new calibration recomputes the robot's steps. A URDF
    and a spec file also carry `AUTO_CALIBRATION` (a built-in robot's spec gives all of it)."""
    from embodiswap.robots.robot import AUTO_CALIBRATION, is_spec_file, spec_files

    files = spec_files(name_or_urdf)
    if files:  # a built-in robot or a spec file: the spec and its URDF
        kind = f"spec:auto{AUTO_CALIBRATION}" if is_spec_file(name_or_urdf) else "builtin"
        return f"{kind}:{Path(name_or_urdf).name}:" + ":".join(file_digest(f) for f in files)
    p = Path(name_or_urdf)
    if p.is_file():
        return f"urdf:auto{AUTO_CALIBRATION}:{file_digest(p)}"
    return f"builtin:{name_or_urdf}"  # not a robot: the ik step's load names the problem


def warm_kinematics(name_or_urdf: str) -> threading.Thread:
    """Build the robot's kinematic chain (importing torch and pytorch-kinematics, about 2 s here),
    the IK module and placement's reach and silhouette models in a background thread, and return
    the thread (join it before the process ends). Started by `warm_once`, so this one-time cost
    overlaps the steps before ik instead of opening the `ik` step; a step that needs the chain
    first waits for it (`Robot.chain`'s lock and Python's import lock). Errors are left to the
    step that needs it."""

    def work() -> None:
        try:
            import embodiswap.robots.ik  # noqa: F401 - torch, and the solver module
            from embodiswap.robots.placement import silhouette_model, workspace

            robot = robot_for(name_or_urdf)
            robot.chain
            # placement's models of the robot alone (cached on it): the reach model and the
            # silhouette's convex parts (the meshes read and hulled, about a second)
            workspace(robot)
            silhouette_model(robot)
        except Exception:  # noqa: BLE001 - the ik step reports it with the clip's name
            pass

    thread = threading.Thread(target=work, name="embodiswap-warm-kinematics", daemon=True)
    thread.start()
    return thread


_WARMING: dict[str, threading.Thread] = {}
_WARMING_LOCK = threading.Lock()


def warm_once(name_or_urdf: str) -> None:
    """`warm_kinematics` for this robot, once per process. The step runner calls it when ik or a
    step upstream of it is about to compute (`tasks.base.run_step`): on a run whose steps all come
    from the cache nothing is warmed; on a fresh run, or one whose settings changed the ik step's
    key, the imports overlap the steps before ik. Where the chain is built already (a Dask worker
    with the preload, a second run in one process) the thread finds it and ends at once."""
    with _WARMING_LOCK:
        if name_or_urdf not in _WARMING:
            if not _WARMING:
                # every caller of the step runner, not only `embodiswap run`: the zero-shot
                # command's datasets, a notebook, a process that stops before its ik step
                atexit.register(join_warm_ups)
            _WARMING[name_or_urdf] = warm_kinematics(name_or_urdf)


def join_warm_ups() -> None:
    """Wait for the warm-ups this process started. A daemon thread still importing torch when the
    interpreter finalises can crash it, so `warm_once` also registers this to run at exit."""
    with _WARMING_LOCK:
        threads = list(_WARMING.values())
    for thread in threads:
        thread.join()
