"""The robot of a run, loaded once per process and shared by the robot steps."""

from __future__ import annotations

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
