"""Synthetic source benchmark (`make bench`): frames per second of `generate_clip`.

Every frame is rendered twice by PyBullet's TinyRenderer (the generator's only renderer, CPU):
once with the hand, once for the hand-free background. The fast path re-renders only bands of
rows around the hand mask; the baseline, measured in the same process on the same clips, renders
the whole background frame (`exact_background=True`). Sizes 320x240, 640x480 and 1280x720;
actions and frames from EMBODISWAP_BENCH_SYNTH_ACTIONS / _FRAMES (default open,pour, 8).
Best of two runs per setting (the machine is shared).
"""

from __future__ import annotations

import os
import time

from embodiswap.storage.sources.synthetic import SynthSettings, generate_clip

ACTIONS = os.environ.get("EMBODISWAP_BENCH_SYNTH_ACTIONS", "open,pour").split(",")
FRAMES = int(os.environ.get("EMBODISWAP_BENCH_SYNTH_FRAMES", 8))
SIZES = ("320x240", "640x480", "1280x720")


def _rate(settings: SynthSettings) -> tuple[float, float]:
    """(frames per second of wall time, CPU ms per frame), best of two runs."""
    wall = cpu = float("inf")
    for _ in range(2):
        t0, c0 = time.perf_counter(), time.process_time()
        for action in settings.actions:
            generate_clip(action, 0, settings)
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    n = len(settings.actions) * settings.frames
    return n / wall, 1000 * cpu / n


def test_bench_synthetic_fps():
    print(f"\nsynthetic clips: renderer TinyRenderer (PyBullet, CPU); actions {','.join(ACTIONS)}, {FRAMES} frames each")
    print("CPU ms/frame is this process's CPU time: on a shared machine it is the steadier number.")
    print(f"{'size':>10} {'frames/s':>9} {'CPU ms/frame':>13} {'full-bg frames/s':>17} {'full-bg CPU ms':>15} {'speed-up':>9}")
    for size in SIZES:
        s = SynthSettings(actions=ACTIONS, frames=FRAMES, size=size, seed=0)
        fast, fast_cpu = _rate(s)
        full, full_cpu = _rate(s.model_copy(update={"exact_background": True}))
        print(f"{size:>10} {fast:9.2f} {fast_cpu:13.1f} {full:17.2f} {full_cpu:15.1f} {full_cpu / fast_cpu:8.2f}x")
