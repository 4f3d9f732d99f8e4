"""`embodiswap train`: train the policy on one action of a dataset; the same command again resumes."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from embodiswap.flows.cli_models import add_model_arguments, model_from_args, option_flag, validation_message


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from embodiswap.flows.policy import TrainRequest
    from embodiswap.models.policy.policy import TrainSettings

    add_model_arguments(parser, TrainRequest)
    add_model_arguments(parser, TrainSettings)
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--verbose", action="store_true", help="show Prefect's own logs")


def prefect_setup(folder: str | Path, verbose: bool) -> None:
    """Prefect for the policy commands: logs to FOLDER/prefect.log; the embedded server gets 120 s to
    start (Prefect's 20 s default timed out on a loaded 2-core machine)."""
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")
    from embodiswap.flows.prefect_env import quiet_prefect

    quiet_prefect(Path(folder) / "prefect.log", verbose)


def execute(request, settings, *, verbose: bool = False) -> dict:
    """Run the train flow (Prefect) and return its summary."""
    prefect_setup(request.out, verbose)
    from embodiswap.flows.policy import train_flow

    return train_flow(request=request.model_dump(), settings=settings.model_dump())


def print_summary(summary: dict) -> None:
    """The end-of-training table."""
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 130)
    t = Table(title=f"training summary ({summary['honesty']})", title_justify="left")
    t.add_column("item")
    t.add_column("value")
    rows = [
        ("backbone", f"{summary['backbone']} ({'pretrained' if summary['pretrained'] else 'random weights'})"),
        ("data", f"{'synthetic' if summary['synthetic'] else 'real'}; action {summary['action']}"),
        ("clips / frames", f"train {summary['train_clips']} / {summary['train_frames']}, held out {summary['held_out_clips']} / {summary['held_out_frames']}"),
        ("trained", f"{summary['train']} ({summary['trainable_parameters']:,} of {summary['parameters']:,} parameters)"),
        ("epochs / steps", f"{summary['epochs']} / {summary['steps']}" + (f" (resumed after epoch {summary['resumed_after_epoch']})" if summary["resumed_after_epoch"] else "")),
        ("train L1", f"{summary['first_train_l1']:.4f} (epoch 1) -> {summary['final_train_l1']:.4f}" if summary["epochs"] else "-"),
        ("held-out L1", "-" if summary["final_held_out_l1"] is None else f"{summary['final_held_out_l1']:.4f}"),
        ("samples/s", "-" if summary["samples_per_s"] is None else f"{summary['samples_per_s']:.1f} (this run)"),
        ("seconds", f"{summary['seconds']:.1f}"),
        ("loss curve", summary["files"]["loss_png"]),
        ("recording", summary["files"]["recording"]),
        ("model", summary["files"]["model"]),
    ]
    for k, v in rows:
        t.add_row(k, v)
    console.print(t)
    console.print(f"evaluate with: embodiswap evaluate --data DATA --model {summary['model_dir']}")


def run(args: argparse.Namespace) -> int:
    from embodiswap.flows.policy import TrainingError, TrainRequest
    from embodiswap.models.registry import UnknownBackendError
    from embodiswap.models.weights import MissingWeightsError
    from embodiswap.models.policy.policy import TrainSettings
    from embodiswap.storage.dataset import DatasetError

    try:
        req = model_from_args(TrainRequest, args)
        settings = model_from_args(TrainSettings, args)
    except Exception as exc:  # the option and the problem, in our words
        print(f"embodiswap train: bad option: {validation_message(exc, None, option_flag)}", file=sys.stderr)
        return 2
    try:
        summary = execute(req, settings, verbose=args.verbose)
    except (TrainingError, MissingWeightsError, UnknownBackendError, DatasetError, FileNotFoundError, KeyError) as exc:
        hint = " (or --random-weights to run it with random weights)" if isinstance(exc, MissingWeightsError) else ""
        print(f"embodiswap train: {exc}{hint}", file=sys.stderr)
        return 2
    except Exception as exc:  # a damaged model folder or dataset chunk: the message, not a traceback
        if args.verbose:
            raise
        print(f"embodiswap train: {type(exc).__name__}: {str(exc).strip()[:500]}\n  the model folder {req.out} or the "
              "dataset may be damaged: `embodiswap info DATA --verify`, or --restart to start the model over "
              "(--verbose shows the traceback)", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print_summary(summary)
    return 0
