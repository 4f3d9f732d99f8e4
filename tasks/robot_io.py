"""The robot of a run, loaded once per process and shared by the robot steps."""

from __future__ import annotations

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
    """What a step's cache key records of the robot: the built-in name, or the URDF's bytes."""
    p = Path(name_or_urdf)
    return f"urdf:{file_digest(p)}" if p.is_file() else f"builtin:{name_or_urdf}"


def warm_kinematics(name_or_urdf: str) -> threading.Thread:
    """Build the robot's kinematic chain (importing torch and pytorch-kinematics, about 2 s here)
    and the IK module in a background thread, and return the thread (join it before the process
    ends). A local run starts it before its flow, so this one-time cost overlaps the first steps
    (ingest, hands) instead of opening the `ik` step; a step that needs the chain first waits for
    it (`Robot.chain`'s lock and Python's import lock). Errors are left to the step that needs it."""

    def work() -> None:
        try:
            import embodiswap.robots.ik  # noqa: F401 - torch, and the solver module

            robot_for(name_or_urdf).chain
        except Exception:  # noqa: BLE001 - the ik step reports it with the clip's name
            pass

    thread = threading.Thread(target=work, name="embodiswap-warm-kinematics", daemon=True)
    thread.start()
    return thread
