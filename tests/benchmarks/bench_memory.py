"""Peak resident memory of whole `embodiswap run` processes against clip length (`make bench`).

Issue 15's check: every step streams its clip in chunks of `pipeline.chunk_frames` frames, so
a synthetic clip of 240 frames at 1280x720 peaks at no more than 1.3x the memory of the same
command with 60 frames. Also measured: the shared kitchen clip
(../shared/data/video/hawor_kitchen_plate.mp4, 121 frames) at its own 1920x1080 with the video
defaults (MediaPipe, GrabCut, no depth, temporal inpainting, visual odometry).

Each run is a fresh process in a fresh dataset; its peak is the ``ru_maxrss`` that ``wait4``
reports for it (the largest resident set of the process or of a child it waited for, as
``/usr/bin/time -v`` reports it), so the numbers include Python, Prefect, PyBullet and Rerun
(about 0.9 GB before any frame). They depend little on machine load; the times do.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

EXE = str(Path(sys.executable).parent / "embodiswap")
KITCHEN = Path(__file__).resolve().parents[3] / "shared" / "data" / "video" / "hawor_kitchen_plate.mp4"
SYNTH = ["--source", "synthetic", "--actions", "open", "--clips", "1", "--size", "1280x720"]
MAX_RATIO = 1.3


def peak_rss(args: list[str], out: Path) -> tuple[float, float]:
    """(peak resident memory in GB, wall seconds) of one `embodiswap run` process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([EXE, "run", "--out", str(out), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env={**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"})
    output = proc.stdout.read().decode(errors="replace")
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise AssertionError(f"embodiswap run {' '.join(args)} failed ({proc.returncode}):\n{output[-3000:]}")
    return usage.ru_maxrss * 1024 / 1e9, seconds  # ru_maxrss is in KiB on Linux


def test_peak_memory_does_not_grow_with_clip_length(tmp_path):
    rows = []
    for frames in (60, 240):
        gb, s = peak_rss([*SYNTH, "--frames", str(frames)], tmp_path / f"synth{frames}.zarr")
        rows.append((f"synthetic {frames} frames 1280x720", gb, s))
    if KITCHEN.is_file():
        gb, s = peak_rss(["--source", "video", "--video", str(KITCHEN)], tmp_path / "kitchen.zarr")
        rows.append(("kitchen clip 121 frames 1920x1080 (video defaults)", gb, s))
    print(f"\n{'run':<52}{'peak RSS GB':>12}{'wall s':>9}")
    for name, gb, s in rows:
        print(f"{name:<52}{gb:>12.2f}{s:>9.0f}")
    ratio = rows[1][1] / rows[0][1]
    print(f"240 / 60 frames peak ratio: {ratio:.3f} (goal <= {MAX_RATIO}); load average {os.getloadavg()[0]:.1f}")
    assert ratio <= MAX_RATIO
    if not KITCHEN.is_file():
        pytest.skip(f"{KITCHEN} is missing: the kitchen row was not measured")
