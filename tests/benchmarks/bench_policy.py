"""Policy benchmarks on the CPU (`make bench`).

- Training throughput of vjepa-tiny + probe, "predictor+probe" (the robot recipe), in samples/s;
  beside it, in the same process, "probe" only (the backbone comparison) and inference alone.
- One forward of vjepa-l on a single 224x224 frame (encoder on the first tubelet's 196 tokens,
  predictor to the 1372 future tokens) in ms, random weights; beside it the encoder alone, so the
  predictor's share shows.
Best of a few repeats (the machine is shared); one torch thread unless EMBODISWAP_BENCH_THREADS.
"""

from __future__ import annotations

import os
import time

import torch

from embodiswap.models.policy.backbones import build_backbone
from embodiswap.models.policy.policy import TrainSettings, build_policy, make_optimizer, predict, training_step
from embodiswap.models.policy.probe import action_inputs
from embodiswap.models.policy.vjepa import frame_to_tubelet

THREADS = int(os.environ.get("EMBODISWAP_BENCH_THREADS", 1))
BATCH = 8


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _batch(n: int, size: int) -> dict[str, torch.Tensor]:
    proprio = torch.eye(4).repeat(n, 1, 1)
    proprio[:, :3, 3] = torch.rand(n, 3)
    return {"frames": torch.rand(n, 3, size, size), "proprio": proprio, "label": torch.rand(n, 9)}


def test_bench_vjepa_tiny_training_throughput():
    torch.set_num_threads(THREADS)
    torch.manual_seed(0)
    results = {}
    for part in ("predictor+probe", "probe"):
        policy = build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, train=part)
        opt = make_optimizer(policy, TrainSettings())
        b = _batch(BATCH, policy.backbone.info.img_size)
        training_step(policy, opt, b)  # warm-up

        def steps(policy=policy, opt=opt, b=b):
            for _ in range(5):
                training_step(policy, opt, b, lr=1e-3)

        results[part] = 5 * BATCH / _best(steps, 3)
    infer = 5 * BATCH / _best(lambda: [predict(policy, b) for _ in range(5)], 3)
    print(
        f"\n[bench_policy] vjepa-tiny (64 px, default probe 384 wide), batch {BATCH}, {THREADS} thread(s):"
        f"\n  train predictor+probe: {results['predictor+probe']:.1f} samples/s"
        f"\n  train probe only:      {results['probe']:.1f} samples/s "
        f"(x{results['probe'] / results['predictor+probe']:.2f} of predictor+probe)"
        f"\n  inference:             {infer:.1f} samples/s (x{infer / results['predictor+probe']:.2f})"
    )
    assert results["predictor+probe"] > 0


def test_bench_vjepa_l_single_frame_forward():
    torch.set_num_threads(THREADS)
    torch.manual_seed(0)
    bb = build_backbone("vjepa-l", allow_random=True).eval()
    frame = torch.rand(1, 3, 224, 224)
    clip = frame_to_tubelet(frame)
    full = enc = float("inf")
    with torch.no_grad():
        bb(frame)  # warm-up
        for _ in range(3):  # interleaved, so load from other users hits both alike
            full = min(full, _best(lambda: bb(frame), 1))
            enc = min(enc, _best(lambda: bb.encoder(clip, bb.context_index), 1))
    print(
        f"\n[bench_policy] vjepa-l, one 224x224 frame, random weights, {THREADS} thread(s):"
        f"\n  encoder (196 tokens) + predictor (1372 targets): {full * 1e3:.0f} ms"
        f"\n  encoder alone: {enc * 1e3:.0f} ms (predictor share {1 - enc / full:.0%})"
    )
    assert full > 0
