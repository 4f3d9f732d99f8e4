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
    parser.add_argument("--contact-sheet", metavar="PNG", help="also write a contact sheet of source frames beside composites")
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
    """Two small tables: steps (how many clips are done, failed, pending, and their time) and clips."""
    from rich.console import Console
    from rich.table import Table

    import sys

    console = Console(width=None if sys.stdout.isatty() else 130)
    steps = Table(title="steps", title_justify="left")
    for col in ("step", "done", "failed", "pending", "seconds"):
        steps.add_column(col, justify="left" if col == "step" else "right")
    for step, counts in summary["per_step"].items():
        secs = sum(c["steps"][step]["seconds"] for c in summary["clips"].values())
        steps.add_row(step, str(counts["done"]), f"[red]{counts['failed']}[/]" if counts["failed"] else "0",
                      str(counts["pending"]), f"{secs:.1f}")
    clips = Table(title="clips", title_justify="left")
    for col in ("clip", "action", "state", "hands found", "why"):
        clips.add_column(col)
    for cid, c in summary["clips"].items():
        rate = c.get("hand_detection_rate")
        why = f"{c['failed_step']}: {c['reason']}" if c["state"] == "failed" else ""
        color = {"done": "green", "failed": "red"}.get(c["state"], "yellow")
        clips.add_row(cid, c["action"] or "", f"[{color}]{c['state']}[/]", "" if rate is None else f"{rate:.0%}", why)
    console.print(steps)
    console.print(clips)
    st = summary["clip_states"]
    console.print(f"{summary['dataset']}: clips {st['done']} done, {st['failed']} failed, {st['partial']} partial; "
                  f"steps {summary['steps_ran']} ran, {summary['steps_cached']} from the cache; {summary.get('seconds', 0):.1f} s")
    quality = [(cid, c["quality"]) for cid, c in summary["clips"].items() if c.get("quality")]
    if quality:
        q = Table(title="errors against the ground truth (synthetic clips)", title_justify="left")
        cols = [("gripper_pos_err_mm", "gripper mm"), ("gripper_rot_err_deg", "gripper deg"), ("robot_mask_iou", "robot IoU"),
                ("inpaint_psnr_db", "inpaint PSNR dB"), ("label_trans_err_mm", "label mm"), ("label_rot_err_deg", "label deg")]
        q.add_column("clip")
        for _, name in cols:
            q.add_column(name, justify="right")
        for cid, v in quality:
            q.add_row(cid, *("-" if v.get(k) is None else f"{v[k]:.3g}" for k, _ in cols))
        console.print(q)


def run(args: argparse.Namespace) -> int:
    try:
        req = model_from_args(RunRequest, args)
        overrides = parse_overrides(args.set)
    except Exception as exc:  # pydantic's message names the field and the problem
        print(f"embodiswap run: {exc}", file=sys.stderr)
        return 2
    try:
        summary = execute(req, overrides, verbose=args.verbose)
    except ValueError as exc:  # bad input found before any clip ran (a SourceError too): nothing was written
        print(f"embodiswap run: {exc}", file=sys.stderr)
        return 2
    if args.contact_sheet:
        from embodiswap.flows.report import contact_sheet

        note = "synthetic clips" if req.source == "synthetic" else ""
        summary["contact_sheet"] = str(contact_sheet(req.out, args.contact_sheet, note=note))
    from embodiswap.tasks.inspect import recording_path

    summary["recordings"] = str(recording_path(req.out, "x").parent)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print_summary(summary)
        if args.contact_sheet:
            print(f"contact sheet: {summary['contact_sheet']}")
        print(f"Rerun recordings: {summary['recordings']}/<clip>.rrd  (open one with: embodiswap inspect {req.out} --clip ID [--serve])")
    if args.strict and summary["clip_states"]["failed"]:
        return 1
    return 0
