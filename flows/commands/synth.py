"""`embodiswap synth --out PATH ...`: synthetic human demonstrations with exact ground truth.

The options are generated from `SynthSettings`: one flag per field, its docstring as help.
"""

from __future__ import annotations

import argparse
import sys
import time
import typing

from embodiswap.storage.sources.synthetic import SynthSettings

# Flags that read better than the field names; every other field is --<field> (underscores as dashes).
_FLAG_HELP_SUFFIX = {"actions": " Comma-separated."}
_SKIP = {"exact_background"}  # a testing knob, not a user option


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --out and one option per `SynthSettings` field."""
    parser.add_argument("--out", required=True, help="dataset folder to create or add to (<name>.zarr)")
    defaults = SynthSettings()
    for name, info in SynthSettings.model_fields.items():
        if name in _SKIP:
            continue
        default = getattr(defaults, name)
        help_ = (info.description or "").replace("\n", " ") + _FLAG_HELP_SUFFIX.get(name, "")
        kw: dict = {"dest": name, "default": None}
        if typing.get_origin(info.annotation) is typing.Literal:
            kw["choices"] = list(typing.get_args(info.annotation))
        elif info.annotation in (int, float):
            kw["type"] = info.annotation
        shown = ",".join(default) if isinstance(default, list) else default
        parser.add_argument(f"--{name.replace('_', '-')}", help=f"{help_} (default: {shown})", **kw)
    parser.add_argument("--force", action="store_true", help="regenerate clips that are already in the dataset")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def settings_from_args(args: argparse.Namespace) -> SynthSettings:
    """The `SynthSettings` given on the command line (unset options keep their defaults)."""
    given = {n: getattr(args, n) for n in SynthSettings.model_fields if n not in _SKIP and getattr(args, n, None) is not None}
    return SynthSettings(**given)


def run(args: argparse.Namespace) -> int:
    """Generate the clips, then print a summary table; returns the exit status."""
    from pydantic import ValidationError
    from rich.console import Console
    from rich.table import Table

    from embodiswap.flows.cli_models import validation_message
    from embodiswap.storage.dataset import Dataset, DatasetError
    from embodiswap.storage.sources.synthetic import write_clips_report

    console = Console(stderr=False)
    try:
        settings = settings_from_args(args)
    except ValidationError as exc:
        print(f"embodiswap synth: bad option: {validation_message(exc, None, lambda n: f'--{n}')}", file=sys.stderr)
        return 2
    try:
        dataset = Dataset.create(args.out)
    except DatasetError as exc:
        print(f"embodiswap synth: cannot open the output dataset: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = write_clips_report(dataset, settings, progress=not args.no_progress, force=args.force)
    total = time.perf_counter() - t0

    table = Table(title=f"synthetic clips in {dataset.path}")
    table.add_column("clip", no_wrap=True)
    table.add_column("action")
    for col in ("frames", "hand in view", "visible kp", "s"):
        table.add_column(col, justify="right")
    table.add_column("")
    for r in rows:
        table.add_row(
            r.clip_id,
            r.action,
            str(r.frames),
            f"{r.hand_valid_frames}/{r.frames}",
            f"{100 * r.visible_keypoints:.0f}%",
            "-" if r.skipped else f"{r.seconds:.1f}",
            "kept" if r.skipped else "written",
        )
    console.print(table)
    made = [r for r in rows if not r.skipped]
    frames = sum(r.frames for r in made)
    rate = f", {frames / max(sum(r.seconds for r in made), 1e-9):.1f} frames/s" if made else ""
    console.print(
        f"{len(made)} written, {len(rows) - len(made)} kept (already there), {settings.size}, hand {settings.hand}, "
        f"seed {settings.seed}, {total:.1f} s{rate} (TinyRenderer)"
    )
    return 0
