"""Four dataset runs started at once against one `prefect server start` (SQLite) all finish, and
no "database is locked" error reaches a run (its exit status, its output or its Prefect log)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXE = str(Path(sys.executable).parent / "embodiswap")


@pytest.mark.slow
def test_four_runs_at_once_on_one_prefect_server(prefect_server, tmp_path):
    env = {**os.environ, "PREFECT_API_URL": prefect_server}
    procs = []
    for i, action in enumerate(("open", "close", "cut", "place")):
        out = tmp_path / f"d{i}.zarr"
        procs.append((out, subprocess.Popen(
            [EXE, "run", "--out", str(out), "--actions", action, "--frames", "4", "--size", "64x48", "--seed", str(i),
             "--set", "inspect.enabled=false", "--strict"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)))
    for out, p in procs:
        text = p.communicate(timeout=900)[0]
        log = (out.parent / f"{out.stem}.logs" / "prefect.log")
        logged = log.read_text() if log.is_file() else ""
        assert p.returncode == 0, text[-2000:]
        assert "database is locked" not in text and "database is locked" not in logged, out
        assert "1 done, 0 failed" in text, text[-1000:]
