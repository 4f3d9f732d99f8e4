"""Policies for the closed loop, behind one interface, and the loop that runs a trial.

A policy maps an `Observation` to the relative hand pose it wants reached one control period
later, T_rel (4, 4) in the current hand frame: exactly what the labels are (PAPER.md section 4:
T_rel = inv(T_world_G[n]) @ T_world_G[n + k]). The baselines:

- `ScriptedPolicy`: reads the simulator's state (the mechanism's joint, the demonstration's path
  for the held object) and asks for the next pose along it: an upper bound showing the task is
  solvable by this controller.
- `NoMotionPolicy`: the identity (stay put): a lower bound.

A trained model folder becomes a policy through `embodiswap.models.policy.deploy.ModelPolicy`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from embodiswap.robots.geometry import invert_pose
from embodiswap.robots.sim.env import Observation, SimEpisode, StepRecord


class ClosedLoopPolicy(Protocol):
    """What the loop needs of a policy."""

    name: str

    def reset(self, episode: SimEpisode) -> None:
        """Called once before a trial's first step."""

    def act(self, obs: Observation) -> np.ndarray:
        """(4, 4) relative hand pose for the next control period, current hand frame."""


class NoMotionPolicy:
    """Always the identity: the robot holds still (the lower bound)."""

    name = "no-motion"

    def reset(self, episode: SimEpisode) -> None:
        pass

    def act(self, obs: Observation) -> np.ndarray:
        return np.eye(4)


class ScriptedPolicy:
    """Follows the task's path from the simulator's state (the upper bound)."""

    name = "scripted"

    def reset(self, episode: SimEpisode) -> None:
        self.episode = episode

    def act(self, obs: Observation) -> np.ndarray:
        ep = self.episode
        du = ep.settings.control_dt_s / ep.settings.demo_duration_s
        target, ep.phase = ep.task.scripted_hand(ep.T_world_hand, ep.phase, du)
        return invert_pose(ep.T_world_hand) @ target


@dataclass
class TrialResult:
    """One trial's outcome.

    Attributes:
        task, policy, seed: what ran.
        success: the task's criterion held at the end.
        value, unit: the criterion's measured value at the end.
        steps: policy steps taken.
        reason: why it failed ("" on success).
        detail: the criterion's line at the end.
        curve: (steps + 1,) criterion value after each step (the first before any step).
        seconds: wall-clock time of the trial.
        timing: seconds spent per part of the loop (render, policy, ik+sim).
    """

    task: str
    policy: str
    seed: int
    success: bool
    value: float
    unit: str
    steps: int
    reason: str
    detail: str
    curve: list[float] = field(default_factory=list)
    seconds: float = 0.0
    timing: dict[str, float] = field(default_factory=dict)

    def as_json(self) -> dict:
        """JSON-ready (non-finite values as None)."""
        def fin(v):
            return float(v) if np.isfinite(v) else None

        return {"task": self.task, "policy": self.policy, "seed": self.seed, "success": self.success,
                "value": fin(self.value), "unit": self.unit, "steps": self.steps, "reason": self.reason,
                "detail": self.detail, "curve": [fin(v) for v in self.curve], "seconds": round(self.seconds, 2),
                "timing": {k: round(v, 3) for k, v in self.timing.items()}}


def default_max_steps(episode: SimEpisode) -> int:
    """Three times the steps the demonstration's duration needs, plus two."""
    s = episode.settings
    return int(3 * np.ceil(s.demo_duration_s / s.control_dt_s) + 2)


def run_trial(episode: SimEpisode, policy: ClosedLoopPolicy, max_steps: int | None = None,
              on_step: Callable[[Observation, StepRecord | None, np.ndarray | None], None] | None = None) -> TrialResult:
    """Run the closed loop until success, a failure that ends the episode, or `max_steps`.

    Args:
        episode: a freshly created episode (it is not closed here).
        policy: the policy.
        max_steps: step limit (default `default_max_steps`).
        on_step: called with each observation, the step that led to it (None for the first) and
            the relative pose the policy asked for (None for the first): recordings and videos.
    """
    import time

    max_steps = default_max_steps(episode) if max_steps is None else max_steps
    timing = {"render": 0.0, "policy": 0.0, "ik+sim": 0.0}
    t_start = time.perf_counter()
    policy.reset(episode)
    t0 = time.perf_counter()
    obs = episode.observe()
    timing["render"] += time.perf_counter() - t0
    curve = [episode.criterion().value]
    if on_step:
        on_step(obs, None, None)
    while not episode.done and episode.steps < max_steps:
        t0 = time.perf_counter()
        T_rel = np.asarray(policy.act(obs), dtype=np.float64)
        t1 = time.perf_counter()
        rec = episode.step(episode.T_world_hand @ T_rel)
        t2 = time.perf_counter()
        obs = episode.observe()
        t3 = time.perf_counter()
        timing["policy"] += t1 - t0
        timing["ik+sim"] += t2 - t1
        timing["render"] += t3 - t2
        curve.append(rec.criterion.value)
        if on_step:
            on_step(obs, rec, T_rel)
    if not episode.success and not episode.failure and episode.task.name == "pour":
        episode.settle(1.0)  # pieces still in the air when the steps ran out may yet land
        curve[-1] = episode.criterion().value
    crit = episode.criterion()
    if crit.success:
        reason = ""
    elif episode.failure:
        reason = episode.failure
    else:
        reason = f"step limit ({max_steps}) reached: {crit.detail}"
    return TrialResult(task=episode.task.name, policy=policy.name, seed=episode.seed, success=crit.success, value=crit.value,
                       unit=crit.unit, steps=episode.steps, reason=reason, detail=crit.detail, curve=curve,
                       seconds=time.perf_counter() - t_start, timing=timing)
