"""The GPU timing script runs its code path on the CPU (--cpu) at tiny size."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "gpu" / "gpu_policy.py"


def test_gpu_script_smoke_on_cpu():
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--cpu", "--warmup", "0", "--repeats", "1"],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("device: CPU") and "bf16" in lines[0]
    row = lines[-1].split()
    assert row[0] == "vjepa-tiny" and float(row[3]) > 0 and float(row[4]) > 0
