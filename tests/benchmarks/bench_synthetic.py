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


def _fps(settings: SynthSettings) -> float:
    best = float("inf")
    for _ in range(2):
        t0 = time.perf_counter()
        for action in settings.actions:
            generate_clip(action, 0, settings)
        best = min(best, time.perf_counter() - t0)
    return len(settings.actions) * settings.frames / best


def test_bench_synthetic_fps():
    print(f"\nsynthetic clips: renderer TinyRenderer (PyBullet, CPU); actions {','.join(ACTIONS)}, {FRAMES} frames each")
    print(f"{'size':>10} {'frames/s':>9} {'ms/frame':>9} {'full-bg frames/s':>17} {'speed-up':>9}")
    for size in SIZES:
        s = SynthSettings(actions=ACTIONS, frames=FRAMES, size=size, seed=0)
        fast = _fps(s)
        full = _fps(s.model_copy(update={"exact_background": True}))
        print(f"{size:>10} {fast:9.2f} {1000 / fast:9.1f} {full:17.2f} {fast / full:8.2f}x")
