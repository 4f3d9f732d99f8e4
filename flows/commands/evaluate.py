"""`embodiswap evaluate`: a trained policy's errors on its held-out clips, beside the two baselines."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="the Zarr dataset the model was trained on")
    parser.add_argument("--model", required=True, help="the model folder written by embodiswap train")
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    parser.add_argument("--verbose", action="store_true", help="show Prefect's own logs")


def execute(data: str, model: str, *, verbose: bool = False) -> dict:
    """Run the evaluate flow and return its result (also written to MODEL/eval.md and eval.json)."""
    from embodiswap.flows.commands.train import prefect_setup

    prefect_setup(model, verbose)
    from embodiswap.flows.policy import evaluate_flow

    return evaluate_flow(data=data, model_dir=model)


def run(args: argparse.Namespace) -> int:
    from embodiswap.flows.policy import TrainingError
    from embodiswap.storage.dataset import DatasetError

    if not Path(args.model).is_dir():
        print(f"embodiswap evaluate: model folder {args.model} does not exist; train one with embodiswap train --out {args.model}", file=sys.stderr)
        return 2
    try:
        result = execute(args.data, args.model, verbose=args.verbose)
    except (TrainingError, DatasetError, FileNotFoundError) as exc:
        print(f"embodiswap evaluate: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a damaged model folder (garbage model.pt, truncated config.json, ...): no traceback
        if args.verbose:
            raise
        print(f"embodiswap evaluate: cannot evaluate the model in {args.model} ({type(exc).__name__}: "
              f"{str(exc).strip().splitlines()[0][:300] if str(exc).strip() else ''}); its files (config.json, model.pt) "
              f"may be damaged: train it again with embodiswap train --out {args.model} --restart "
              "(--verbose shows the traceback)", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2, default=str))
    else:
        print(result["markdown"])
        print(f"\nwritten to {Path(args.model) / 'eval.md'}")
    return 0
