"""`embodiswap info PATH [--json]`: a dataset's clips and the state of each step."""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from typing import Any

from embodiswap.storage.dataset import RESERVED_DATASET_ATTRS, STEP_STATUSES, Dataset, DatasetError

MISSING = "missing"
"""Summary state of a step that a clip has no marker for (while other clips have one)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument("path", help="the dataset folder (<name>.zarr)")
    parser.add_argument("--json", action="store_true", help="print one machine-readable JSON object instead of tables")
    parser.add_argument("--verify", action="store_true",
                        help="also read every chunk of every array (present, checksum, decodes); exit 1 when one is damaged")


def verify(dataset: Dataset) -> list[dict[str, Any]]:
    """Every damaged array of the dataset: ``[{"clip", "array", "chunk", "problem", "step", "fix"}]``."""
    from embodiswap.storage.dataset import DamagedArrayError

    try:
        from embodiswap.tasks.base import writer_step
    except ImportError:  # the pipeline is optional for reading a dataset
        writer_step = None
    out = []
    for cid, problems in dataset.verify().items():
        for p in problems:
            if isinstance(p, DamagedArrayError):
                step = writer_step(p.array) if writer_step else ""
                out.append({"clip": cid, "array": p.array, "chunk": p.chunk, "problem": p.problem, "step": step,
                            "fix": f"embodiswap run --out {dataset.path} --repair (recomputes step {step})"})
            else:
                out.append({"clip": cid, "array": "", "chunk": "zarr.json", "problem": str(p), "step": "",
                            "fix": "restore the clip's zarr.json from a copy, or delete the clip folder and rerun its source"})
    return out


def describe(dataset: Dataset) -> dict[str, Any]:
    """A JSON-able report of a dataset: its clips, each clip's steps, and counts.

    Returns:
        ``{"path", "schema_version", "image_codec", "attrs", "clips": [{"id", "source", "action",
        "hand", "size", "num_frames", "arrays", "steps": {step: {status, reason, seconds}},
        "robot_over_actor": {coverage, area_ratio, frames} or None}],
        "summary": {"clips", "frames", "actions": {action: n}, "steps": {step: {state: n}}}}``.
        A clip whose attributes cannot be read has ``"error"`` instead of its attributes.
    """
    attrs = dataset.attrs
    clips = []
    for clip in dataset.clips():
        entry: dict[str, Any] = {"id": clip.id}
        try:
            info = clip.info
            entry.update(source=info.source, action=info.action, hand=clip.acting_hand, size=list(info.size), num_frames=info.num_frames)
            entry["robot_over_actor"] = _coverage(clip.attrs)
            entry["yield"] = _yield(clip.attrs)
            entry["steps"] = {
                name: {"status": m.status, "reason": m.reason, "seconds": round(m.seconds, 3)}
                for name, m in sorted(clip.steps().items())
            }
        except DatasetError as exc:
            entry.update(error=str(exc), steps={})
        entry["arrays"] = clip.array_names()
        clips.append(entry)
    step_names = _pipeline_order({s for c in clips for s in c["steps"]})
    step_counts = {
        s: dict(Counter(c["steps"][s]["status"] if s in c["steps"] else MISSING for c in clips)) for s in step_names
    }
    return {
        "path": str(dataset.path),
        "schema_version": attrs.get("schema_version"),
        "image_codec": attrs.get("image_codec"),
        "attrs": {k: v for k, v in attrs.items() if k not in RESERVED_DATASET_ATTRS},
        "clips": clips,
        "summary": {
            "clips": len(clips),
            "frames": sum(c.get("num_frames", 0) for c in clips),
            "actions": dict(sorted(Counter(c.get("action", "?") for c in clips).items())),
            "steps": step_counts,
        },
    }


SHOWN_FRAMES = 6
"""Most hands-left frame numbers a row of `info`'s table lists."""


def _frames_list(frames: list | None) -> str:
    """" (frames 1, 40, 84)" for the hands-left frames, the first SHOWN_FRAMES and a count of the rest."""
    frames = list(frames or [])
    if not frames:
        return ""
    more = f" and {len(frames) - SHOWN_FRAMES} more" if len(frames) > SHOWN_FRAMES else ""
    return f" (frame{'s' if len(frames) > 1 else ''} {', '.join(str(t) for t in frames[:SHOWN_FRAMES])}{more})"


def _coverage(attrs: dict[str, Any]) -> dict[str, Any] | None:
    """How well the robot covers the human arm it replaces (the `quality` step's numbers), or None."""
    q = attrs.get("quality") or {}
    if "robot_actor_coverage" not in q:
        return None
    return {"coverage": q["robot_actor_coverage"], "area_ratio": q.get("robot_actor_area_ratio"),
            "frames": q.get("coverage_frames", 0), "hands_left": q.get("hands_left_share"),
            "hands_left_frames": list(q.get("hands_left_frames") or []),
            # None: measured before the quality step counted them (its version 5)
            "oversize_frames": None if "robot_actor_oversize_frames" not in q else list(q["robot_actor_oversize_frames"])}


def _yield(attrs: dict[str, Any]) -> dict[str, Any] | None:
    """Shares of the clip's frames with a hand found, the robot drawn (IK valid) and a label, or None
    before the hands step ran."""
    if attrs.get("hands_detection_rate") is None:
        return None
    return {"hands": attrs.get("hands_detection_rate"), "robot": attrs.get("ik_valid_fraction"),
            "labels": attrs.get("labels_valid_fraction"), "robot_of_hand": attrs.get("ik_valid_of_hand_frames"),
            "labels_of_possible": attrs.get("labels_valid_of_possible"), "misfits": _misfits(attrs),
            "not_wearer": attrs.get("segment_not_wearer_frames"), "skin_arms": attrs.get("segment_skin_arm_frames")}


def _misfits(attrs: dict) -> int | None:
    """Frames with a hand given no pose because the depth map disagrees with it: its size
    (`retarget.max_depth_ratio`) or its palm (`retarget.max_palm_turn_deg`); None before retarget
    measured either."""
    counts = [attrs.get(k) for k in ("retarget_depth_misfit_frames", "retarget_palm_contradicted_frames")]
    return None if all(c is None for c in counts) else sum(c or 0 for c in counts)


def _pipeline_order(names: set[str]) -> list[str]:
    """Steps in the order of the per-clip DAG, then any others by name."""
    try:
        from embodiswap.tasks.dag import STEP_NAMES
    except ImportError:  # the pipeline is optional for reading a dataset
        STEP_NAMES = ()
    rank = {s: i for i, s in enumerate(STEP_NAMES)}
    return sorted(names, key=lambda s: (rank.get(s, len(rank)), s))


_STYLE = {"done": "green", "failed": "bold red", "running": "yellow", MISSING: "dim"}


def _print_tables(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    import sys

    # a log or a pipe gets the whole table; a terminal its own width
    console = Console(width=None if sys.stdout.isatty() else 200)
    summary = report["summary"]
    console.print(
        f"[bold]{report['path']}[/]  schema {report['schema_version']}, images {report['image_codec']}, "
        f"{summary['clips']} clips, {summary['frames']} frames"
    )
    steps = list(summary["steps"])
    table = Table(title="clips (step state and seconds)")
    for column in ("clip", "action", "hand", "size", "frames", *steps):
        table.add_column(column, justify="right" if column == "frames" else "left")
    problems = []
    for clip in report["clips"]:
        if "error" in clip:
            table.add_row(clip["id"], "[red]bad attributes[/]", "", "", "", *["" for _ in steps])
            problems.append((clip["id"], "attributes", clip["error"]))
            continue
        cells = []
        for step in steps:
            marker = clip["steps"].get(step)
            if marker is None:
                cells.append(f"[{_STYLE[MISSING]}]-[/]")
                continue
            short = {"done": "ok", "failed": "FAIL", "running": "run"}.get(marker["status"], marker["status"])
            cells.append(f"[{_STYLE[marker['status']]}]{short}[/] {marker['seconds']:.1f}")
            if marker["status"] == "failed":
                problems.append((clip["id"], step, marker["reason"] or "(no reason given)"))
        w, h = clip["size"]
        table.add_row(clip["id"], clip["action"], clip["hand"], f"{w}x{h}", str(clip["num_frames"]), *cells)
    console.print(table)
    yields = [(c["id"], c["yield"]) for c in report["clips"] if c.get("yield")]
    if yields:
        table = Table(title="frames with a hand found, the robot drawn (IK valid) and a label (share of the clip's frames; "
                            "then of the frames with a hand, and of those that can have a label: a hand now and at the look-ahead; "
                            "misfits: hands whose size or palm disagrees with the depth map, given no pose; arms by skin: frames where "
                            "an arm no detector found was masked by the clip's skin colour; other hand an object: frames "
                            "where the other hand's track is not joined to the image border, left in the scene)")
        for column in ("clip", "hand found", "robot drawn", "labelled", "drawn / with a hand", "labelled / can be", "misfits",
                       "arms by skin", "other hand an object"):
            table.add_column(column, justify="left" if column == "clip" else "right")
        keys = ("hands", "robot", "labels", "robot_of_hand", "labels_of_possible")
        for cid, y in yields:
            table.add_row(cid, *("-" if y.get(k) is None else f"{y[k]:.0%}" for k in keys),
                          "-" if y.get("misfits") is None else str(y["misfits"]),
                          "-" if y.get("skin_arms") is None else str(y["skin_arms"]),
                          "-" if y.get("not_wearer") is None else str(y["not_wearer"]))
        console.print(table)
    covered = [(c["id"], c["robot_over_actor"]) for c in report["clips"] if c.get("robot_over_actor")]
    if covered:
        from embodiswap.tasks.quality import OVERSIZE_RATIO
        cover = Table(title="robot over the human arm (quality step; median over IK-valid frames), and valid "
                            "composite frames where a hand detector still finds a hand where the actor was")
        for column in ("clip", "coverage of the arm", "area ratio robot/arm", "frames", f"robot over {OVERSIZE_RATIO:g}x the arm",
                       "hands left"):
            cover.add_column(column, justify="left" if column == "clip" else "right")
        for cid, q in covered:
            over = q.get("oversize_frames")
            cover.add_row(cid, "-" if q["coverage"] is None else f"{q['coverage']:.0%}",
                          "-" if q["area_ratio"] is None else f"{q['area_ratio']:.2f}", str(q["frames"]),
                          "-" if over is None else str(len(over)) + _frames_list(over),
                          "-" if q.get("hands_left") is None else f"{q['hands_left']:.0%}" + _frames_list(q.get("hands_left_frames")))
        console.print(cover)
    if problems:
        failed = Table(title="failures")
        for column in ("clip", "step", "reason"):
            failed.add_column(column)
        for row in problems:
            failed.add_row(*row)
        console.print(failed)
    if steps:
        counts = Table(title="steps")
        states = [*STEP_STATUSES, MISSING]
        counts.add_column("step")
        for state in states:
            counts.add_column(state, justify="right")
        for step, by_state in summary["steps"].items():
            counts.add_row(step, *[str(by_state.get(state, 0)) for state in states])
        console.print(counts)


def run(args: argparse.Namespace) -> int:
    """Print the report; exit status 2 when the path is not a readable dataset."""
    try:
        ds = Dataset.open(args.path, mode="r")
        report = describe(ds)
        if getattr(args, "verify", False):
            report["verify"] = verify(ds)
    except DatasetError as exc:
        print(f"embodiswap info: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_tables(report)
        if "verify" in report:
            _print_verify(report)
    return 1 if report.get("verify") else 0


def _print_verify(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 200)
    if not report["verify"]:
        console.print("verify: every chunk of every array is present and decodes")
        return
    t = Table(title="damaged arrays")
    for column in ("clip", "array", "chunk", "problem", "fix"):
        t.add_column(column)
    for p in report["verify"]:
        t.add_row(p["clip"], p["array"], p["chunk"], p["problem"], p["fix"])
    console.print(t)
    console.print(f"verify: {len(report['verify'])} damaged; fix: embodiswap run --out {report['path']} --repair")
