"""`embodiswap robots list` and `embodiswap robots check URDF_OR_NAME`: the built-in robots, and
whether any URDF loads, solves IK and renders."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    sub.add_parser("list", help="list the built-in robots").add_argument("--json", action="store_true", help="print JSON")
    check = sub.add_parser("check", help="load a robot, solve IK on random reachable poses, render a preview")
    check.add_argument("robot", metavar="URDF_OR_NAME", help="a built-in robot name, a URDF path or a robot.json (URDF and calibration)")
    check.add_argument("--tool-link", default=None, help="the link IK drives (default: end of the longest movable chain)")
    check.add_argument("--package-path", action="append", default=[], metavar="DIR",
                       help="folder to search for package://NAME/ meshes (repeatable)")
    check.add_argument("--poses", type=int, default=200, help="random reachable tool poses to solve (default 200)")
    check.add_argument("--seed", type=int, default=0, help="random seed")
    check.add_argument("--renderer", choices=["auto", "tiny", "egl"], default="auto",
                       help="auto: EGL on a GPU when the machine has it, else TinyRenderer")
    check.add_argument("--preview", default=None, metavar="PNG",
                       help="where to write the preview image (default: <name>_preview.png in the current folder)")
    check.add_argument("--json", action="store_true", help="print the report as JSON")


def _list(args) -> int:
    from embodiswap.robots.robot import builtin_robots, load_robot

    rows = []
    for name, folder in builtin_robots().items():
        r = load_robot(name)
        rows.append({"name": name, "dof": r.dof, "tool_link": r.tool_link, "gripper": r.gripper.kind,
                     "aperture_range_m": list(r.gripper.aperture_range_m), "urdf": str(r.urdf.source), "folder": str(folder)})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    t = Table(title="built-in robots")
    for col in ("name", "dof", "tool link", "gripper", "aperture (mm)", "URDF"):
        t.add_column(col)
    for r in rows:
        lo, hi = r["aperture_range_m"]
        t.add_row(r["name"], str(r["dof"]), r["tool_link"], r["gripper"], f"{lo * 1000:.1f}-{hi * 1000:.1f}", r["urdf"])
    Console().print(t)
    return 0


def _vec(v, digits: int = 2) -> str:
    return "(" + ", ".join(f"{x:.{digits}f}" for x in v) + ")"


def _check(args) -> int:
    import numpy as np
    import torch

    from embodiswap.robots.check import check_robot
    from embodiswap.robots.robot import load_robot
    from embodiswap.robots.urdf import URDFError

    torch.set_num_threads(1)  # the batched solve is small; more threads only fight over cores
    try:
        robot = load_robot(args.robot, tool_link=args.tool_link, package_paths=args.package_path)
    except URDFError as e:
        print(f"robots check: cannot load {args.robot}\n{e}", file=sys.stderr)
        return 2
    try:
        if args.json:
            report, preview = check_robot(robot, poses=args.poses, seed=args.seed, renderer=args.renderer)
        else:
            from rich.console import Console

            with Console(stderr=True).status(f"solving IK for {args.poses} poses and rendering {robot.name} ..."):
                report, preview = check_robot(robot, poses=args.poses, seed=args.seed, renderer=args.renderer)
    except URDFError as e:  # found while solving or drawing it
        print(f"robots check: cannot use {args.robot}\n{e}", file=sys.stderr)
        return 2
    import cv2

    out = Path(args.preview or f"{robot.name}_preview.png")
    cv2.imwrite(str(out), preview[..., ::-1])
    d = report.as_dict()
    d["preview"] = str(out.resolve())
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"robots check: {robot.name}", show_header=False)
    t.add_column("what")
    t.add_column("value")
    t.add_row("URDF", d["urdf"])
    t.add_row("dof", str(d["dof"]))
    t.add_row("tool link", d["tool_link"])
    lo, hi = d["aperture_range_m"]
    t.add_row("gripper joints", f"{', '.join(d['gripper_joints'])} (opening {lo * 1000:.0f}-{hi * 1000:.0f} mm)"
              if d["gripper_joints"] else "-")
    cal, T = d["hand_calibration"], np.asarray(d["T_tool_hand"])
    if cal["source"] == "auto":
        how = (f"read off the gripper's meshes{' (one moving jaw)' if cal['one_moving_jaw'] else ''}: the hand's forward axis "
               f"on the approach {_vec(cal['approach'])}, its palm normal on the closing axis {_vec(cal['closing_axis'])}, the "
               f"palm centre {_vec(T[:3, 3], 3)} m (tool frame); a robot.json's T_tool_hand replaces it")
    elif np.allclose(T, np.eye(4)):
        how = "identity: the tool frame is the hand frame (no gripper to read a calibration off; a robot.json can give one)"
    else:
        how = f"the robot's spec: forward axis {_vec(T[:3, 0])}, palm normal {_vec(T[:3, 2])}, palm centre {_vec(T[:3, 3], 3)} m"
    t.add_row("hand to tool", how)
    t.add_row("reach", f"wrist {d['reach_m'][0]:.2f}-{d['reach_m'][1]:.2f} m from its shoulder (2nd-99.5th percentile of its "
              "poses; a human arm: about 0.55-0.6 m shoulder to wrist). The placement puts the base behind and below "
              "the camera, where a shoulder is; an arm too short to reach the hand from there is stood near the hand instead, "
              "in front of the camera as on a table")
    t.add_row("IK success", f"{d['ik_success_rate']:.3f} of {d['ik_poses']} poses (bounds "
              f"{robot.spec.ik.max_position_error_m * 1000:.1f} mm, {robot.spec.ik.max_orientation_error_deg:.2f} deg)")
    t.add_row("IK median error", f"{d['ik_median_position_error_mm']:.4f} mm, {d['ik_median_orientation_error_deg']:.4f} deg")
    t.add_row("IK time", f"{d['ik_ms_per_pose']:.1f} ms per pose (batched)")
    t.add_row("render", f"{d['render_ms']:.1f} ms at {d['render_size'][0]}x{d['render_size'][1]} ({d['renderer']})")
    t.add_row("renderer note", d["render_note"])
    t.add_row("preview", d["preview"])
    for w in d["warnings"]:
        t.add_row("[yellow]warning[/yellow]", w)
    Console().print(t)
    return 0


def run(args) -> int:
    return _list(args) if args.action == "list" else _check(args)
