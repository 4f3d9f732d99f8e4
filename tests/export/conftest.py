"""An EPIC-layout dataset run through the pipeline once for the export tests (two 8-frame clips at 160x90)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "datasets"))
from epic_layout import ROWS, make_epic_root, write_annotations  # noqa: E402

EXE = str(Path(sys.executable).parent / "embodiswap")


def epic_run_args(tmp: Path, shared_data: Path, out: Path) -> list[str]:
    root = make_epic_root(tmp, shared_data)
    ann = tmp / "EPIC_100_validation.csv"
    if not ann.exists():
        write_annotations(ann, ROWS)
    return ["run", "--out", str(out), "--source", "epic", "--epic-root", str(root), "--annotations", str(ann),
            "--verb-classes", str(shared_data / "annotations" / "epic100" / "EPIC_100_verb_classes.csv"),
            "--size", "160x90", "--robot", "ur10_2f85", "--json"]


def run_cli(args: list[str]) -> dict:
    proc = subprocess.run([EXE, *args], capture_output=True, text=True, env={**os.environ}, timeout=900)
    assert proc.returncode == 0, f"{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return json.loads(proc.stdout[proc.stdout.index("{"):])


@pytest.fixture(scope="session")
def epic_dataset(prefect_server, shared_data, tmp_path_factory) -> tuple[Path, list[str], dict]:
    """(dataset path, the run's arguments, its summary)."""
    tmp = tmp_path_factory.mktemp("epic-export")
    out = tmp / "epic.zarr"
    args = epic_run_args(tmp, shared_data, out)
    summary = run_cli(args)
    return out, args, summary
