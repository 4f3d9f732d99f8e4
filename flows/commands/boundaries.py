"""`embodiswap boundaries`: a dataset's Therblig action boundaries (`<dataset>/boundaries.json`).

    embodiswap boundaries propose --data DS [--clips A,B] [--force]   # from the hand track
    embodiswap boundaries show --data DS [--json]
    embodiswap boundaries set --data DS --clip C --start S --end E [--hand left|right]
    embodiswap boundaries clear --data DS --clip C

Then `embodiswap run --out DS --source existing` (or the same run command again) applies them:
only `labels` and what follows it are recomputed.
"""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    p = sub.add_parser("propose", help="propose boundaries from each clip's hand track (grasp to release)")
    p.add_argument("--data", required=True, metavar="DS.zarr")
    p.add_argument("--clips", type=lambda s: [c for c in s.split(",") if c], default=None, metavar="A,B,...")
    p.add_argument("--force", action="store_true", help="also replace boundaries a person set (origin manual)")
    p.add_argument("--json", action="store_true")
    s = sub.add_parser("show", help="print the boundaries")
    s.add_argument("--data", required=True, metavar="DS.zarr")
    s.add_argument("--json", action="store_true")
    st = sub.add_parser("set", help="set one clip's boundary (frames 0-based, both ends included)")
    st.add_argument("--data", required=True, metavar="DS.zarr")
    st.add_argument("--clip", required=True)
    st.add_argument("--start", type=int, required=True)
    st.add_argument("--end", type=int, required=True)
    st.add_argument("--hand", choices=("left", "right"), default=None)
    st.add_argument("--note", default="")
    c = sub.add_parser("clear", help="remove one clip's boundary")
    c.add_argument("--data", required=True, metavar="DS.zarr")
    c.add_argument("--clip", required=True)


def propose_dataset(data: str, clips: list[str] | None = None, *, force: bool = False) -> dict:
    """Propose a boundary for every clip with a hand track; keeps manual ones unless `force`.

    Returns:
        {"proposed": {clip: boundary dict}, "kept": {clip: why}, "skipped": {clip: why}}.
    """
    import numpy as np

    from embodiswap.storage import boundaries as B
    from embodiswap.storage.export.mcap import camera_poses
    from embodiswap.storage.policy_data import open_dataset

    ds = open_dataset(data)
    current = B.load(ds.path).clips
    changes, out = {}, {"proposed": {}, "kept": {}, "skipped": {}}
    for cid in clips or ds.clip_ids():
        clip = ds.clip(cid)
        m = clip.step("hands")
        if m is None or m.status != "done":
            out["skipped"][cid] = "hands step not done (run the dataset first)"
            continue
        if cid in current and current[cid].origin == "manual" and not force:
            out["kept"][cid] = "set by a person (--force replaces it)"
            continue
        poses, _ = camera_poses(ds, cid)
        ap = clip.read_array("retarget/aperture") if clip.has_array("retarget/aperture") else None
        b, _signals = B.propose(clip.read_array("hands/keypoints_3d"), np.asarray(clip.read_array("hands/valid"), bool),
                                float(clip.info.fps), T_world_camera=poses, aperture=ap)
        if cid in current and current[cid].hand:
            b = b.model_copy(update={"hand": current[cid].hand})
        changes[cid] = b
        out["proposed"][cid] = b.model_dump(mode="json")
    if changes:
        B.update(ds.path, changes, num_frames={c: ds.clip(c).info.num_frames for c in changes})
    return out


def run(args: argparse.Namespace) -> int:
    from embodiswap.storage import boundaries as B
    from embodiswap.storage.dataset import DatasetError

    try:
        if args.action == "propose":
            r = propose_dataset(args.data, args.clips, force=args.force)
            if args.json:
                print(json.dumps(r, indent=2))
            else:
                for cid, b in r["proposed"].items():
                    print(f"{cid}: frames {b['start']}..{b['end']} ({b['note']})")
                for cid, why in {**r["kept"], **r["skipped"]}.items():
                    print(f"{cid}: left as it is: {why}")
                print(f"{len(r['proposed'])} proposed -> {B.boundaries_path(args.data)}; apply them with the run command "
                      "(only labels and what follows are recomputed)")
        elif args.action == "show":
            b = B.load(args.data)
            if args.json:
                print(json.dumps(b.model_dump(mode="json"), indent=2))
            for cid, c in b.clips.items():
                if not args.json:
                    print(f"{cid}: frames {c.start}..{c.end}, hand {c.hand or '(clip)'}, {c.origin}"
                          + (f", {len(c.sub_actions)} sub-actions" if c.sub_actions else "") + (f" -- {c.note}" if c.note else ""))
        elif args.action == "set":
            from embodiswap.storage.policy_data import open_dataset

            ds = open_dataset(args.data)
            n = ds.clip(args.clip).info.num_frames
            B.update(ds.path, {args.clip: B.ClipBoundary(start=args.start, end=args.end, hand=args.hand, note=args.note)},
                     num_frames={args.clip: n})
            print(f"{args.clip}: frames {args.start}..{args.end} saved in {B.boundaries_path(args.data)}")
        else:
            B.update(args.data, {args.clip: None})
            print(f"{args.clip}: boundary removed")
    except (B.BoundaryError, DatasetError, ValueError) as exc:
        print(f"embodiswap boundaries: {exc}", file=sys.stderr)
        return 2
    return 0
