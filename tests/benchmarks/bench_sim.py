"""Closed-loop rollout benchmark (`make bench`): policy steps per second of the sim loop.

One step = policy (crop + forward) + IK + simulation of one control period + rendering the next
frame (scene with its light, robot alone, composite). The baseline in the same process is the
scripted policy (no network), so the ratio shows what the network adds; the share of each part is
printed for both. vjepa-tiny runs with random weights (no released weights at this size): timing
only, its outcomes mean nothing. One torch thread, frames at 320x240 (the zero-shot default).
"""

from __future__ import annotations

import time

import torch

from embodiswap.models.policy.deploy import ModelPolicy
from embodiswap.models.policy.policy import build_policy
from embodiswap.models.policy.probe import action_inputs
from embodiswap.robots.robot import load_robot
from embodiswap.robots.sim.env import EpisodeSettings, SimEpisode
from embodiswap.robots.sim.policies import ScriptedPolicy, run_trial

TASKS = {"open": 0.2, "pour": 0.5, "place": 0.4}
TRIALS = 2
STEPS = 6


def _measure(robot, make_policy) -> dict[str, float]:
    total = {"render": 0.0, "policy": 0.0, "ik+sim": 0.0}
    steps = 0
    for task, dt in TASKS.items():
        for seed in range(TRIALS):
            ep = SimEpisode.create(task, 500 + seed, robot, EpisodeSettings(size=(320, 240), control_dt_s=dt))
            try:
                res = run_trial(ep, make_policy(task), max_steps=STEPS)
            finally:
                ep.close()
            steps += res.steps
            for k, v in res.timing.items():
                total[k] += v
    seconds = sum(total.values())
    return {"steps": steps, "seconds": seconds, "steps_per_s": steps / seconds, **{f"share_{k}": v / seconds for k, v in total.items()}}


def test_rollout_loop_speed():
    torch.set_num_threads(1)
    robot = load_robot("ur10_2f85")
    base = _measure(robot, lambda task: ScriptedPolicy())

    def model(task):
        torch.manual_seed(0)
        return ModelPolicy(build_policy("vjepa-tiny", action_inputs(task), allow_random=True), name="vjepa-tiny (random weights)")

    net = _measure(robot, model)
    print()
    for name, r in (("scripted (baseline)", base), ("vjepa-tiny, random weights", net)):
        print(f"sim loop {name:28s}: {r['steps']} steps in {r['seconds']:.1f} s = {r['steps_per_s']:.2f} steps/s; "
              f"render {r['share_render']:.0%}, policy {r['share_policy']:.0%}, ik+sim {r['share_ik+sim']:.0%}")
    print(f"sim loop ratio vjepa-tiny / scripted steps per second: {net['steps_per_s'] / base['steps_per_s']:.2f}")
    assert net["steps"] > 0 and base["steps"] > 0
