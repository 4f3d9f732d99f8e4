"""Helpers shared by the fault tests (`make test`) and the campaign (`make faults`).

Every bad input is one `BadInput`: the command line, what its message must name, and whether
it runs against the existing dataset (whose every file is hashed before and after).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

EXE = str(Path(sys.executable).parent / "embodiswap")
SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"
VIDEO = SHARED / "video" / "hawor_kitchen_plate.mp4"


def tree_hash(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (arrays, chunks, attributes), by relative path.

    The run lock's record is left out: it is empty whenever no run holds the dataset."""
    out = {}
    for folder, _, files in os.walk(root):
        for f in files:
            p = Path(folder) / f
            if f == ".embodiswap-run.lock":
                continue
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def arrays_of(path: Path) -> dict[str, np.ndarray]:
    """Every array of every clip, decoded, by ``clip/array``."""
    from embodiswap.storage.dataset import Dataset

    ds = Dataset.open(path, "r")
    return {f"{c}/{n}": ds.clip(c).read_array(n) for c in ds.clip_ids() for n in ds.clip(c).array_names()}


def same_arrays(a: Path, b: Path) -> list[str]:
    """Names of the arrays that differ (bit for bit) between two datasets, or that only one has."""
    x, y = arrays_of(a), arrays_of(b)
    bad = sorted(set(x) ^ set(y))
    bad += [k for k in sorted(set(x) & set(y)) if x[k].shape != y[k].shape or x[k].tobytes() != y[k].tobytes()]
    return bad


@dataclass
class BadInput:
    """One bad input: ``args`` after ``embodiswap``; ``names``: words its message must contain."""

    kind: str
    args: list[str]
    names: list[str] = field(default_factory=list)
    on_dataset: bool = True


def make_inputs(tmp: Path) -> dict[str, Path]:
    """The broken files of the corpus, made in ``tmp``."""
    import cv2

    tmp.mkdir(parents=True, exist_ok=True)
    f = {}
    f["truncated"] = tmp / "truncated.mp4"
    f["truncated"].write_bytes(VIDEO.read_bytes()[:4000] if VIDEO.is_file() else b"\x00\x00\x00\x18ftypmp42")
    f["empty"] = tmp / "empty.mp4"
    f["empty"].write_bytes(b"")
    f["text"] = tmp / "notes.mp4"
    f["text"].write_text("this is not a video\n" * 20)
    f["mixed"] = tmp / "mixed"
    f["mixed"].mkdir(exist_ok=True)
    cv2.imwrite(str(f["mixed"] / "0001.png"), np.zeros((48, 64, 3), np.uint8))
    cv2.imwrite(str(f["mixed"] / "0002.png"), np.zeros((40, 60, 3), np.uint8))
    f["one"] = tmp / "one"
    f["one"].mkdir(exist_ok=True)
    cv2.imwrite(str(f["one"] / "0001.png"), np.full((48, 64, 3), 90, np.uint8))
    f["frames"] = tmp / "frames"
    f["frames"].mkdir(exist_ok=True)
    for i in range(4):
        cv2.imwrite(str(f["frames"] / f"{i:04d}.png"), np.full((48, 64, 3), 40 * i, np.uint8))
    f["bad_k"] = tmp / "bad_k.json"
    f["bad_k"].write_text(json.dumps({"fx": -5, "fy": 500, "cx": 32, "cy": 24}))
    f["garbled_k"] = tmp / "garbled_k.json"
    f["garbled_k"].write_text("{fx: 500,")
    link = '<link name="{0}"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>'
    joint = '<joint name="{0}" type="revolute"><parent link="{1}"/><child link="{2}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
    f["broken_urdf"] = tmp / "broken.urdf"
    f["broken_urdf"].write_text('<robot name="x"><link name="a">')
    f["xacro_urdf"] = tmp / "xacro.urdf"
    f["xacro_urdf"].write_text('<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:property name="l" value="1"/>'
                               + link.format("a") + '</robot>')
    f["meshless_urdf"] = tmp / "meshless.urdf"
    f["meshless_urdf"].write_text('<robot name="x"><link name="a"><visual><geometry><mesh filename="meshes/nowhere.stl"/>'
                                  '</geometry></visual></link>' + link.format("b") + joint.format("j", "a", "b") + '</robot>')
    f["jointless_urdf"] = tmp / "jointless.urdf"
    f["jointless_urdf"].write_text('<robot name="x">' + link.format("a") + '</robot>')
    f["two_root_urdf"] = tmp / "tworoot.urdf"
    f["two_root_urdf"].write_text('<robot name="x">' + link.format("a") + link.format("b") + link.format("c") + link.format("d")
                                  + joint.format("j1", "a", "b") + joint.format("j2", "c", "d") + '</robot>')
    f["a_file"] = tmp / "a_file.zarr"
    f["a_file"].write_text("not a dataset")
    f["not_model"] = tmp / "not_a_model"
    f["not_model"].mkdir(exist_ok=True)
    (f["not_model"] / "config.json").write_text('{"request": {"action": "op')
    (f["not_model"] / "model.pt").write_bytes(b"garbage" * 100)
    return f


def corpus(ds: Path, tmp: Path) -> list[BadInput]:
    """At least 18 kinds of bad input, each with the words its message must contain."""
    f = make_inputs(tmp)
    run = ["run", "--out", str(ds)]
    syn = ["--actions", "open", "--frames", "6", "--size", "96x72"]
    vid = ["--source", "video", "--fov-deg", "70", "--video"]
    return [
        BadInput("truncated video", [*run, *vid, str(f["truncated"])], ["truncated.mp4"]),
        BadInput("empty video file", [*run, *vid, str(f["empty"])], ["empty.mp4"]),
        BadInput("text file as video", [*run, *vid, str(f["text"])], ["notes.mp4"]),
        BadInput("mixed-size image folder", [*run, *vid, str(f["mixed"])], ["sizes", "--size"]),
        BadInput("one-frame clip, frames past its end", [*run, *vid, str(f["one"]), "--frame-range", "3:9"], ["frames", "select no frame"]),
        BadInput("bad intrinsics (negative focal)", [*run, "--source", "video", "--video", str(f["frames"]), "--intrinsics",
                                                     str(f["bad_k"])], ["bad_k.json", "focal"]),
        BadInput("garbled intrinsics JSON", [*run, "--source", "video", "--video", str(f["frames"]), "--intrinsics",
                                             str(f["garbled_k"])], ["garbled_k.json", "JSON"]),
        BadInput("missing intrinsics file", [*run, "--source", "video", "--video", str(f["frames"]), "--intrinsics",
                                             str(tmp / "nowhere.json")], ["nowhere.json", "does not exist"]),
        BadInput("field of view 0", [*run, *vid[:2], "--fov-deg", "0", "--video", str(f["frames"])], ["fov", "between 1 and 179"]),
        BadInput("absurd size", [*run, *syn[:4], "--size", "100000x3"], ["size", "8192"]),
        BadInput("absurd frame count", [*run, "--actions", "open", "--frames", "100000000", "--size", "96x72"], ["frames", "GiB"]),
        BadInput("reversed frame range", [*run, *vid, str(f["frames"]), "--frame-range", "50:10"], ["frames", "select no frame"]),
        BadInput("broken URDF", [*run, *syn, "--robot", str(f["broken_urdf"])], ["broken.urdf"]),
        BadInput("xacro-laden URDF", [*run, *syn, "--robot", str(f["xacro_urdf"])], ["xacro.urdf", "xacro"]),
        BadInput("mesh-less URDF", [*run, *syn, "--robot", str(f["meshless_urdf"])], ["meshless.urdf", "nowhere.stl"]),
        BadInput("joint-less URDF", [*run, *syn, "--robot", str(f["jointless_urdf"])], ["jointless.urdf"]),
        BadInput("two-root URDF", [*run, *syn, "--robot", str(f["two_root_urdf"])], ["tworoot.urdf"]),
        BadInput("old spelling --source dataset", [*run, "--source", "dataset"], ["--source existing"]),
        BadInput("unknown robot", [*run, *syn, "--robot", "ur11_fancy"], ["ur11_fancy", "ur10_2f85"]),
        BadInput("unknown action", [*run, "--actions", "juggle", "--frames", "6"], ["juggle", "open"]),
        BadInput("unknown --set key", [*run, *syn, "--set", "render.feather=2"], ["feather", "--set"]),
        BadInput("mistyped --set value", [*run, *syn, "--set", "render.feather_px=two"], ["feather_px", "--set"]),
        BadInput("non-finite --set value", [*run, *syn, "--set", "labels.lookahead_s.open=1e309"], ["lookahead_s.open", "finite"]),
        BadInput("unwritable --out", ["run", "--out", "/proc/embodiswap-test.zarr", *syn], ["/proc", "cannot write"], on_dataset=False),
        BadInput("--out names a file", ["run", "--out", str(f["a_file"]), *syn], ["a_file.zarr", "is a file"], on_dataset=False),
        BadInput("train on a folder that is not a dataset", ["train", "--data", str(tmp), "--action", "open", "--out",
                                                             str(tmp / "m")], [str(tmp)], on_dataset=False),
        BadInput("evaluate a damaged model folder", ["evaluate", "--data", str(ds), "--model", str(f["not_model"])],
                 ["not_a_model"], on_dataset=False),
    ]


def run_bad(case: BadInput, timeout: float = 300) -> tuple[int, str]:
    """Run one bad input; (exit status, stdout + stderr)."""
    env = {**os.environ, "COLUMNS": "200"}
    p = subprocess.run([EXE, *case.args], capture_output=True, text=True, timeout=timeout, env=env)
    return p.returncode, p.stdout + p.stderr


def judge(case: BadInput, rc: int, text: str) -> str:
    """'' when the answer is right, else what is wrong with it."""
    if rc == 0:
        return "exit status 0"
    if "Traceback (most recent call last)" in text:
        return "a traceback reached the terminal"
    missing = [n for n in case.names if n.lower() not in text.lower()]
    if missing:
        return f"the message does not name {missing}: {text.strip()[-300:]}"
    return ""
