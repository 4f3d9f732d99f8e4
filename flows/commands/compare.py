"""`embodiswap compare-backbones`: the paper's frozen-backbone comparison on your data."""

from __future__ import annotations

import argparse
import json
import sys

from embodiswap.flows.cli_models import add_model_arguments, model_from_args, option_flag, validation_message


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from embodiswap.flows.policy import CompareRequest
    from embodiswap.models.policy.policy import TrainSettings

    add_model_arguments(parser, CompareRequest)
    add_model_arguments(parser, TrainSettings, skip=("train",))  # the comparison trains the probe only
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--verbose", action="store_true", help="show Prefect's own logs")


def run(args: argparse.Namespace) -> int:
    from embodiswap.flows.policy import CompareRequest, TrainingError
    from embodiswap.flows.commands.train import prefect_setup
    from embodiswap.models.policy.policy import TrainSettings
    from embodiswap.storage.dataset import DatasetError

    try:
        req = model_from_args(CompareRequest, args)
        settings = model_from_args(TrainSettings, args)
    except Exception as exc:  # the option and the problem, in our words
        print(f"embodiswap compare-backbones: bad option: {validation_message(exc, None, option_flag)}", file=sys.stderr)
        return 2
    prefect_setup(req.out, args.verbose)
    from embodiswap.flows.policy import compare_flow

    try:
        result = compare_flow(request=req.model_dump(), settings=settings.model_dump())
    except (TrainingError, DatasetError, ValueError) as exc:
        print(f"embodiswap compare-backbones: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2, default=str))
    else:
        print(result["markdown"])
        print(f"\ntable: {result['table']}\nchart: {result['chart']}")
    return 0
