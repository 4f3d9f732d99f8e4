"""`embodiswap run`: create or continue a robot-composited dataset; running it again resumes."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from embodiswap.flows.cli_models import add_model_arguments, model_from_args
from embodiswap.flows.requests import RunRequest


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_model_arguments(parser, RunRequest)
    parser.add_argument("--strict", action="store_true", help="exit non-zero if any clip failed")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--verbose", action="store_true", help="show Prefect's own logs")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a pipeline setting by its dotted name, e.g. render.feather_px=2 (value as JSON)")


def parse_overrides(items: list[str]) -> dict:
    """['labels.noise_seed=3'] -> {'labels': {'noise_seed': 3}} (values parsed as JSON when they can be)."""
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item!r} is not KEY=VALUE")
        try:
            v = json.loads(value)
        except json.JSONDecodeError:
            v = value
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = v
    return out


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def execute(req: RunRequest, overrides: dict | None = None, *, verbose: bool = False) -> dict:
    """Run the dataset flow for a request and return its summary."""
    from embodiswap.flows.prefect_env import quiet_prefect, task_runner

    out = Path(req.out)
    quiet_prefect(out.parent / f"{out.name.removesuffix('.zarr')}.logs" / "prefect.log", verbose)
    from embodiswap.flows.pipeline import dataset_flow
    from embodiswap.flows.requests import clip_entries
    from embodiswap.tasks.settings import PipelineSettings

    settings = req.pipeline_settings()
    if overrides:
        settings = PipelineSettings.model_validate(_merge(settings.model_dump(), overrides))
    entries = clip_entries(req)
    flow = dataset_flow.with_options(task_runner=task_runner(req.runner, req.workers, req.dask_address))
    return flow(dataset=str(out), clips=entries, settings=settings.model_dump(mode="json"), only_failed=req.only_failed)


def print_summary(summary: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    from embodiswap.tasks.dag import STEP_NAMES

    console = Console(stderr=False)
    table = Table(title=f"{summary['dataset']}: clips per step")
    table.add_column("clip")
    table.add_column("action")
    table.add_column("state")
    for s in STEP_NAMES:
        table.add_column(s, justify="center")
    marks = {"done": "[green]ok[/]", "failed": "[red]FAIL[/]", "pending": "[dim]-[/]"}
    for cid, c in summary["clips"].items():
        table.add_row(cid, c["action"] or "", c["state"], *(marks[c["steps"][s]["status"]] for s in STEP_NAMES))
    console.print(table)
    st = summary["clip_states"]
    console.print(f"clips: {st['done']} done, {st['failed']} failed, {st['partial']} partial | "
                  f"steps: {summary['steps_ran']} ran, {summary['steps_cached']} from the cache | {summary.get('seconds', 0):.1f} s")
    for cid, c in summary["clips"].items():
        if c["state"] == "failed":
            console.print(f"[red]clip {cid}[/]: step {c['failed_step']} failed: {c['reason']}")
    q = summary.get("quality_table")
    if q:
        console.print(q)


def run(args: argparse.Namespace) -> int:
    try:
        req = model_from_args(RunRequest, args)
        overrides = parse_overrides(args.set)
    except Exception as exc:  # pydantic's message names the field and the problem
        print(f"embodiswap run: {exc}", file=sys.stderr)
        return 2
    summary = execute(req, overrides, verbose=args.verbose)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print_summary(summary)
    if args.strict and summary["clip_states"]["failed"]:
        return 1
    return 0
