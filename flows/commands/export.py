"""`embodiswap export`: a dataset's labelled clips as LeRobot (v3.0, v2.1), MCAP or diffusion_policy data.

One episode per clip whose `labels` step is done; `--valid-only` keeps only the frames with a
valid label. The output is written beside `--out` and renamed into place when complete; an
existing output is refused unless `--force`. Prints progress, then the bytes per frame.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from embodiswap.storage.export import FORMATS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, metavar="DS.zarr", help="the dataset to export")
    parser.add_argument("--format", required=True, choices=FORMATS, help="lerobot-v3 | lerobot-v2.1 | mcap (a folder of .mcap, "
                        "one per clip) | diffusion-policy (a zarr format 2 replay buffer)")
    parser.add_argument("--out", required=True, metavar="PATH", help="the folder to create")
    parser.add_argument("--valid-only", action="store_true", help="only the frames with a valid label")
    parser.add_argument("--clips", type=lambda s: [c for c in s.split(",") if c], default=None, metavar="A,B,...",
                        help="only these clips (default: every clip whose labels are done)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--verbose", action="store_true", help="show the traceback of a failure")


def export(data: str | Path, fmt: str, out: str | Path, *, clips: list[str] | None = None, valid_only: bool = False,
           force: bool = False, show_progress: bool = True) -> dict:
    """Export a dataset; returns the summary (episodes, frames, bytes, bytes per frame, skipped clips).

    Raises:
        ExportError: unknown format, an existing output without `force`, no exportable clip, mixed fps or sizes.
        DatasetError: the dataset cannot be opened.
    """
    from embodiswap.storage.export import common
    from embodiswap.storage.policy_data import open_dataset

    if fmt not in FORMATS:
        raise common.ExportError(f"unknown format {fmt!r}. Fix: one of {', '.join(FORMATS)}")
    ds = open_dataset(data)
    sel = common.select_clips(ds, clips, valid_only=valid_only)
    total = sum(ds.clip(c).info.num_frames for c in sel.clip_ids)
    t0 = time.perf_counter()
    with common.output_path(out, force=force, what=fmt, protect=(data,)) as tmp:
        progress = common.Progress(total, f"export {fmt}", enabled=show_progress and sys.stderr.isatty())
        try:
            if fmt.startswith("lerobot"):
                from embodiswap.storage.export import lerobot

                result = lerobot.export(ds, tmp, sel.clip_ids, version="v3.0" if fmt == "lerobot-v3" else "v2.1",
                                        valid_only=valid_only, progress=progress)
            elif fmt == "mcap":
                from embodiswap.storage.export import mcap

                result = mcap.export(ds, tmp, sel.clip_ids, valid_only=valid_only, progress=progress)
            else:
                from embodiswap.storage.export import diffusion_policy

                result = diffusion_policy.export(ds, tmp, sel.clip_ids, valid_only=valid_only, progress=progress)
        finally:
            progress.close()
        size = common.tree_bytes(tmp)
    frames = int(result["frames"])
    return {"format": fmt, "out": str(Path(out)), "dataset": str(ds.path), **result, "bytes": size,
            "bytes_per_frame": round(size / frames, 1) if frames else None, "seconds": round(time.perf_counter() - t0, 2),
            "skipped": sel.skipped}


def run(args: argparse.Namespace) -> int:
    from embodiswap.storage.dataset import DatasetError
    from embodiswap.storage.export.common import ExportError

    try:
        s = export(args.data, args.format, args.out, clips=args.clips, valid_only=args.valid_only, force=args.force)
    except (ExportError, DatasetError, OSError) as exc:
        if args.verbose:
            raise
        print(f"embodiswap export: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"{s['out']}: {s['format']}, {s['episodes']} episodes, {s['frames']} frames, {s['bytes'] / 1e6:.2f} MB, "
          f"{s['bytes_per_frame'] / 1e3 if s['bytes_per_frame'] else 0:.1f} kB per frame, {s['seconds']:.1f} s")
    for cid, why in s["skipped"].items():
        print(f"  left out {cid}: {why}")
    return 0
