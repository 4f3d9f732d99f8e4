"""Time the V-JEPA policy on a CUDA GPU: forward and one training step of vjepa-l and vjepa-h in bf16.

Standalone (not collected by pytest):

    .venv/bin/python tests/gpu/gpu_policy.py                 # CUDA: vjepa-l and vjepa-h
    .venv/bin/python tests/gpu/gpu_policy.py --batch 32 --sizes vjepa-l
    .venv/bin/python tests/gpu/gpu_policy.py --cpu           # smoke check of the same code, vjepa-tiny

Random weights (no checkpoint is needed to time). For each size: the forward of the policy on a batch
of single frames (encoder on the first tubelet, predictor to the future tubelets, probe) under
bf16 autocast, and one training step ("predictor+probe": forward, L1 loss, backward, AdamW step),
best of --repeats after --warmup, plus the peak GPU memory.
"""

from __future__ import annotations

import argparse
import sys
import time

import torch

from embodiswap.models.policy.policy import TrainSettings, build_policy, make_optimizer, training_step
from embodiswap.models.policy.probe import action_inputs


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _best_ms(fn, device: torch.device, warmup: int, repeats: int) -> float:
    for _ in range(warmup):
        fn()
    _sync(device)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def time_size(size: str, batch: int, device: torch.device, warmup: int, repeats: int, train: str) -> dict:
    """Forward and training-step times (ms) of one policy size on a batch of single frames."""
    torch.manual_seed(0)
    policy = build_policy(size, action_inputs("open"), allow_random=True, train=train).to(device)
    s = policy.backbone.info.img_size
    proprio = torch.eye(4, device=device).repeat(batch, 1, 1)
    b = {
        "frames": torch.rand(batch, 3, s, s, device=device),
        "proprio": proprio,
        "label": torch.rand(batch, 9, device=device),
    }
    opt = make_optimizer(policy, TrainSettings())
    amp = torch.autocast(device.type, dtype=torch.bfloat16)

    def forward():
        with torch.no_grad(), amp:
            policy.train(False)
            policy(b["frames"], b["proprio"])

    def step():
        training_step(policy, opt, b, lr=1e-3, amp_dtype=torch.bfloat16)

    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    fwd = _best_ms(forward, device, warmup, repeats)
    trn = _best_ms(step, device, warmup, repeats)
    peak = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else float("nan")
    d = policy.describe()
    return {
        "size": size, "batch": batch, "forward_ms": fwd, "train_step_ms": trn, "peak_gib": peak,
        "params_m": d["parameters"] / 1e6, "trainable_m": d["trainable_parameters"] / 1e6,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cpu", action="store_true", help="smoke check on the CPU (default sizes: vjepa-tiny)")
    parser.add_argument("--sizes", default=None, help="comma-separated backbone names (default vjepa-l,vjepa-h; vjepa-tiny with --cpu)")
    parser.add_argument("--batch", type=int, default=None, help="frames per batch (default 32; 2 with --cpu)")
    parser.add_argument("--train", default="predictor+probe", choices=["predictor+probe", "probe"], help="what the step trains")
    parser.add_argument("--warmup", type=int, default=2, help="untimed runs first")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (best is reported)")
    args = parser.parse_args(argv)

    if args.cpu:
        device = torch.device("cpu")
        torch.set_num_threads(1)
    elif torch.cuda.is_available():
        device = torch.device("cuda")
        torch.backends.cuda.matmul.allow_tf32 = True
    else:
        print("no CUDA GPU found; run with --cpu for a smoke check", file=sys.stderr)
        return 2
    sizes = (args.sizes or ("vjepa-tiny" if args.cpu else "vjepa-l,vjepa-h")).split(",")
    batch = args.batch or (2 if args.cpu else 32)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"device: {name}; torch {torch.__version__}; bf16 autocast; batch {batch}; train {args.train}")
    print(f"{'size':<12}{'params M':>10}{'trainable M':>13}{'forward ms':>12}{'step ms':>10}{'frames/s':>10}{'peak GiB':>10}")
    for size in sizes:
        r = time_size(size, batch, device, args.warmup, args.repeats, args.train)
        print(
            f"{r['size']:<12}{r['params_m']:>10.1f}{r['trainable_m']:>13.1f}{r['forward_ms']:>12.1f}"
            f"{r['train_step_ms']:>10.1f}{batch / r['train_step_ms'] * 1e3:>10.1f}{r['peak_gib']:>10.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
