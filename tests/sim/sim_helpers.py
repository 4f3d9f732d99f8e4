"""Tiny simulated tasks for tests: a task's scene and physics without a robot or a camera."""

from __future__ import annotations

import numpy as np

from embodiswap.robots._pybullet import pybullet, quiet_fds
from embodiswap.robots.hand import sample_hand_shape
from embodiswap.robots.sim.actions import ACTIONS
from embodiswap.robots.sim.scene import Builder
from embodiswap.robots.sim.tasks import SIM_DT, SIM_TASKS


def build_task(name: str, seed: int = 0, kind: str | None = None):
    """The task `name` built from a seeded scene (for open/close: the first seed whose prop is `kind`),
    with the grasp attached at the demonstration's start; returns (task, client)."""
    pb = pybullet()
    for s in range(seed, seed + 50):
        with quiet_fds():
            client = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, -9.81, physicsClientId=client)
        pb.setTimeStep(SIM_DT, physicsClientId=client)
        rng = np.random.default_rng([s, 7])
        act = ACTIONS[name](rng, sample_hand_shape(rng, "right"))
        act.build(Builder(client, 1.0))
        if kind is not None and getattr(act, "kind", None) != kind:
            pb.disconnect(client)
            continue
        task = SIM_TASKS[name](act, Builder(client, 1.0), rng)
        task.attach(task.demo_hand(0.0))
        return task, client
    raise AssertionError(f"no seed gives a {kind} for {name}")


def close(client: int) -> None:
    pybullet().disconnect(client)
