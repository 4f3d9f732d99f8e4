"""`embodiswap sim list|rollout`: the simulated tasks, and closed-loop trials of a policy on one.

    embodiswap sim list --json
    embodiswap sim rollout --task open --policy scripted --trials 5 --seed 0 --json
    embodiswap sim rollout --task open --policy out/zero-shot/models/open-composited --video open.mp4
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="sim_command", metavar="list|rollout", required=True)
    ls = sub.add_parser("list", help="the simulated tasks and their success criteria")
    ls.add_argument("--json", action="store_true", help="print the list as JSON")
    ro = sub.add_parser("rollout", help="run a policy closed loop on a simulated task")
    ro.add_argument("--task", required=True, help="open, close, pour, cut or place")
    ro.add_argument("--policy", required=True, help="scripted, no-motion, or a model folder from embodiswap train")
    ro.add_argument("--trials", type=int, default=5, help="number of trials (default 5)")
    ro.add_argument("--seed", type=int, default=0, help="seed of the first trial; trial k uses seed + k (default 0)")
    ro.add_argument("--max-steps", type=int, default=None, help="policy steps per trial (default: 3x the demonstration's, plus 2)")
    ro.add_argument("--video", metavar="OUT.mp4", help="write every trial's frames into one video")
    ro.add_argument("--record", metavar="DIR", default="out/sim", help="folder for one Rerun recording per trial (default out/sim)")
    ro.add_argument("--robot", default="ur10_2f85", help="built-in robot name or URDF path (default ur10_2f85)")
    ro.add_argument("--size", default="320x240", help="frame size WxH, as the training composites (default 320x240)")
    ro.add_argument("--frames", type=int, default=36, help="frames of the synthetic demonstrations (their duration at --fps)")
    ro.add_argument("--fps", type=float, default=30.0, help="frame rate of the demonstrations (default 30)")
    ro.add_argument("--device", default="cpu", help="where a model runs: cpu, cuda, auto (default cpu)")
    ro.add_argument("--json", action="store_true", help="print the outcome as JSON")
    ro.add_argument("--verbose", action="store_true", help="show tracebacks")


def _size(text: str) -> tuple[int, int]:
    from embodiswap.storage.video import parse_size

    size = parse_size(text)
    if size is None:
        raise ValueError(f"--size {text!r}: give WxH, e.g. 320x240")
    return size


def run(args: argparse.Namespace) -> int:
    from embodiswap.flows.sim import SimError, dumps, rollout, task_list

    if args.sim_command == "list":
        tasks = task_list()
        if args.json:
            print(dumps({"tasks": [t["name"] for t in tasks], "details": tasks}))
        else:
            for t in tasks:
                print(f"{t['name']:6s} ({t['mode']}): success when {t['success']}")
        return 0
    try:
        import torch

        torch.set_num_threads(1)
        out = rollout(args.task, args.policy, trials=args.trials, seed=args.seed, max_steps=args.max_steps, video=args.video,
                      record_dir=args.record, robot=args.robot, size=_size(args.size), demo_frames=args.frames, fps=args.fps,
                      device=args.device, progress=not args.json)
    except (SimError, ValueError, FileNotFoundError) as exc:
        if args.verbose:
            raise
        print(f"embodiswap sim rollout: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(dumps(out))
    else:
        lo, hi = out["wilson_95"]
        print(f"{out['task']} with {out['policy']}: {out['successes']}/{out['n_trials']} succeeded "
              f"(success_rate {out['success_rate']:.2f}, 95% Wilson {lo:.2f}-{hi:.2f}) in {out['seconds']} s")
        print("  seconds per step: " + ", ".join(f"{k} {v:.3f}" for k, v in out["timing_s_per_step"].items()))
    return 0
