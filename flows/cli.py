"""The `embodiswap` console script: one subcommand per job.

Each subcommand lives in its own module under `embodiswap.flows.commands` and exposes
`add_arguments(parser)` and `run(args) -> int`. Modules are imported only when their command
runs, so `embodiswap --help` stays fast and a missing optional package breaks only its command.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

# name -> (module, one-line help). A new command is one line here and one module.
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("embodiswap.flows.commands.synth", "make synthetic human demonstrations with exact ground truth"),
    "info": ("embodiswap.flows.commands.info", "list a dataset's clips and the state of each step"),
    "robots": ("embodiswap.flows.commands.robots", "list built-in robots, or check any URDF (IK, render)"),
    "run": ("embodiswap.flows.commands.run", "turn human clips into a robot-composited, labelled dataset"),
    "inspect": ("embodiswap.flows.commands.inspect", "open a clip's Rerun recording"),
    "train": ("embodiswap.flows.commands.train", "train the policy on a dataset"),
    "evaluate": ("embodiswap.flows.commands.evaluate", "evaluate a trained policy against baselines"),
    "compare-backbones": ("embodiswap.flows.commands.compare", "the frozen-backbone comparison of the paper"),
    "dashboard": ("embodiswap.flows.commands.dashboard", "serve the web dashboard with a Prefect server"),
    "export": ("embodiswap.flows.commands.export", "export a dataset to LeRobot (v3.0, v2.1), MCAP or diffusion_policy"),
    "boundaries": ("embodiswap.flows.commands.boundaries", "propose, show or set a dataset's Therblig action boundaries"),
    "sim": ("embodiswap.flows.commands.sim", "simulated robot tasks: list them, run a policy closed loop"),
    "zero-shot": ("embodiswap.flows.commands.zero_shot", "the paper's zero-shot experiment in simulation, end to end"),
}


def _available() -> dict[str, tuple[str, str]]:
    return {name: spec for name, spec in COMMANDS.items() if importlib.util.find_spec(spec[0]) is not None}


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and run one subcommand; returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    commands = _available()
    parser = argparse.ArgumentParser(prog="embodiswap", description="EmbodiSwap: human video in, robot data out.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_) in commands.items():
        sub.add_parser(name, help=help_, add_help=False)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        parser.print_help() if (not argv or argv[0] in ("-h", "--help")) else parser.error(
            f"unknown command {argv[0]!r}; known: {', '.join(commands)}"
        )
        return 0
    name = argv[0]
    module = importlib.import_module(commands[name][0])
    cmd_parser = argparse.ArgumentParser(prog=f"embodiswap {name}", description=commands[name][1])
    module.add_arguments(cmd_parser)
    args = cmd_parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except RuntimeError as exc:  # any command that runs a flow starts the embedded Prefect server
        from embodiswap.flows.prefect_env import server_start_message

        message = server_start_message(exc)
        if message is None or getattr(args, "verbose", False):
            raise
        print(f"embodiswap {name}: {message}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
