"""`embodiswap zero-shot --out DIR`: the paper's zero-shot experiment in simulation (a Prefect flow).

Options are generated from `ZeroShotSettings`. Running the same command again resumes; a new
`--trials` runs only the new trials.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from embodiswap.flows.cli_models import add_model_arguments
    from embodiswap.flows.zero_shot import ZeroShotSettings

    add_model_arguments(parser, ZeroShotSettings)
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--verbose", action="store_true", help="show Prefect's own logs and tracebacks")


def _problem(settings) -> str | None:
    """What is wrong with the robot or the device (they need loading to check), or None."""
    from embodiswap.flows.commands.run import robot_problem

    if (problem := robot_problem(settings.robot)) is not None:
        return problem
    from embodiswap.models.policy.trainer import device_problem

    return device_problem(settings.device)


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from embodiswap.flows.cli_models import model_from_args, option_flag, validation_message
    from embodiswap.flows.zero_shot import ZeroShotSettings

    try:
        settings = model_from_args(ZeroShotSettings, args)
    except (ValidationError, ValueError) as exc:
        print(f"embodiswap zero-shot: bad option: {validation_message(exc, None, option_flag)}", file=sys.stderr)
        return 2
    if (problem := _problem(settings)) is not None:  # before anything is written
        print(f"embodiswap zero-shot: {problem}", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(max(1, settings.threads))
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "600")  # a loaded 2-core machine
    from embodiswap.flows.prefect_env import quiet_prefect

    Path(settings.out).mkdir(parents=True, exist_ok=True)
    quiet_prefect(Path(settings.out) / "prefect.log", args.verbose)
    from embodiswap.flows.sim import dumps
    from embodiswap.flows.zero_shot import zero_shot_flow

    import contextlib

    try:
        # progress (training epochs, trials) goes to stderr, so that --json leaves stdout to the JSON
        with contextlib.redirect_stdout(sys.stderr):
            result = zero_shot_flow(settings=settings.model_dump())
    except Exception as exc:  # the message names the stage's problem; the traceback only with --verbose
        if args.verbose:
            raise
        print(f"embodiswap zero-shot: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(dumps(result))
    else:
        print(Path(result["table"]).read_text())
        print(f"chart: {result['chart']}")
    return 0
