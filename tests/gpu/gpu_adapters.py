"""Run every installed paper-model adapter on a real clip on a CUDA GPU and print ms per frame.

Not collected by pytest (tests/gpu is outside the test paths). Usage, from the repository root:

    .venv/bin/python tests/gpu/gpu_adapters.py [--video PATH] [--intrinsics JSON] [--frames 30]
        [--size 1280x720] [--device cuda]

Weights come from environment variables (or the same names as --options, lower case without
the prefix, e.g. --sam2-checkpoint):

    EMBODISWAP_SAM2_CHECKPOINT      sam2.1_hiera_large.pt (EMBODISWAP_SAM2_CONFIG: its config name)
    EMBODISWAP_DEPTH_ANYTHING_DIR   Depth-Anything-V2-Metric-Indoor-*-hf folder
    EMBODISWAP_UNIDEPTH_DIR         unidepth-v2-vitl14 folder
    EMBODISWAP_LAMA_CHECKPOINT      big-lama.pt
    EMBODISWAP_OMNIERASER_BASE      FLUX.1-dev folder; EMBODISWAP_OMNIERASER_LORA, EMBODISWAP_OMNIERASER_PIPELINE
    EMBODISWAP_HAWOR_REPO           HaWoR checkout (with its weights and MANO)

With no GPU, or an adapter's package or weights missing, it prints what it skipped and why.
Hands for the prompts come from HaWoR when it runs, else from the embedded MediaPipe backend;
the mask for the inpainters from SAM2 when it runs, else from GrabCut.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared" / "data"

SETTINGS = {  # adapter -> (stage, backend, {setting: env var})
    "hawor": ("hands", "hawor", {"repo_dir": "EMBODISWAP_HAWOR_REPO"}),
    "sam2-video": ("segment", "sam2", {"checkpoint": "EMBODISWAP_SAM2_CHECKPOINT", "config": "EMBODISWAP_SAM2_CONFIG"}),
    "sam2-image": ("segment", "sam2", {"checkpoint": "EMBODISWAP_SAM2_CHECKPOINT", "config": "EMBODISWAP_SAM2_CONFIG"}),
    "depth-anything": ("depth", "depth-anything", {"model_dir": "EMBODISWAP_DEPTH_ANYTHING_DIR"}),
    "unidepth": ("depth", "unidepth", {"model_dir": "EMBODISWAP_UNIDEPTH_DIR"}),
    "lama": ("inpaint", "lama", {"checkpoint": "EMBODISWAP_LAMA_CHECKPOINT"}),
    "omnieraser": ("inpaint", "omnieraser", {"base_dir": "EMBODISWAP_OMNIERASER_BASE", "lora": "EMBODISWAP_OMNIERASER_LORA",
                                             "pipeline_file": "EMBODISWAP_OMNIERASER_PIPELINE"}),
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--video", default=str(SHARED / "video" / "hawor_kitchen_plate.mp4"))
    p.add_argument("--intrinsics", default=str(SHARED / "camera" / "hd1080_intrinsics.json"))
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--size", default=None, help="WxH to resize to (default: the video's)")
    p.add_argument("--device", default="cuda")
    p.add_argument("--only", default="", help="comma-separated adapters to run (default: all)")
    for env in sorted({e for _, _, m in SETTINGS.values() for e in m.values()}):
        p.add_argument("--" + env.removeprefix("EMBODISWAP_").lower().replace("_", "-"), dest=env, default=os.environ.get(env))
    args = p.parse_args(argv)

    import torch

    from embodiswap.models.optional import MissingDependencyError
    from embodiswap.models.protocols import ClipFrames, HandTrack
    from embodiswap.models.registry import load_backend
    from embodiswap.models.weights import MissingWeightsError
    from embodiswap.storage.video import parse_frames, parse_size, read_intrinsics, read_video

    size = parse_size(args.size)
    rgb, fps = read_video(args.video, parse_frames(f"0:{args.frames}"), size)
    T, H, W = rgb.shape[:3]
    K = read_intrinsics(args.intrinsics, width=W, height=H)
    clip = ClipFrames(clip_id=Path(args.video).stem, rgb=rgb, K=K, fps=fps)
    print(f"clip {clip.clip_id}: {T} frames at {W}x{H}, fx {K[0, 0]:.1f} px")
    gpu = torch.cuda.is_available()
    print(f"device: {torch.cuda.get_device_name(0) if gpu else 'no CUDA GPU'}; torch {torch.__version__}")
    only = {s for s in args.only.split(",") if s}
    results: list[tuple[str, str]] = []

    def settings_for(name: str) -> dict:
        return {k: getattr(args, env) for k, env in SETTINGS[name][2].items() if getattr(args, env)}

    def timed(name: str, extra: dict, call):
        """Build the adapter and run it once; returns its output or None (with the reason recorded)."""
        if only and name not in only:
            return None
        if not gpu and args.device.startswith("cuda"):
            results.append((name, "skipped: no CUDA GPU"))
            return None
        stage, backend, _ = SETTINGS[name]
        try:
            t0 = time.perf_counter()
            model = load_backend(stage, backend, device=args.device, **settings_for(name), **extra)
            load_s = time.perf_counter() - t0
        except (MissingDependencyError, MissingWeightsError) as exc:
            results.append((name, f"skipped: {exc}"))
            return None
        torch.cuda.synchronize() if gpu else None
        t0 = time.perf_counter()
        out = call(model)
        torch.cuda.synchronize() if gpu else None
        ms = (time.perf_counter() - t0) * 1000 / T
        results.append((name, f"{ms:8.1f} ms/frame (load {load_s:.1f} s), peak GPU {torch.cuda.max_memory_allocated() / 2**30:.1f} GiB" if gpu else f"{ms:8.1f} ms/frame"))
        if gpu:
            torch.cuda.reset_peak_memory_stats()
        del model
        torch.cuda.empty_cache() if gpu else None
        return out

    with tempfile.TemporaryDirectory() as work:
        hands = timed("hawor", {"work_dir": work}, lambda m: m(clip))
    if hands is None:
        try:
            hands = load_backend("hands", "mediapipe")(clip)
            print(f"hands from mediapipe: found in {hands.valid.mean():.0%} of frames")
        except (MissingDependencyError, MissingWeightsError, FileNotFoundError) as exc:
            print(f"no hands for the prompts ({exc}); SAM2 gets none")
            hands = HandTrack(np.zeros((T, 21, 2), np.float32), np.zeros((T, 21, 3), np.float32), np.zeros(T, bool),
                              np.tile(np.eye(4), (T, 1, 1)), "right", np.zeros(T, np.float32))
    else:
        print(f"hands from HaWoR: found in {hands.valid.mean():.0%} of frames")
    mask = timed("sam2-video", {"mode": "video", "chunk_frames": 16}, lambda m: m(clip, hands))
    image_mask = timed("sam2-image", {"mode": "image"}, lambda m: m(clip, hands))
    mask = mask if mask is not None else image_mask
    if mask is None:
        mask = np.asarray(load_backend("segment", "grabcut")(clip, hands), bool) if hands.valid.any() else np.zeros((T, H, W), bool)
    print(f"mask covers {mask.mean():.1%} of the pixels")
    for name in ("depth-anything", "unidepth"):
        est = timed(name, {}, lambda m: m(clip, hands))
        if est is not None:
            d = est.depth_m
            print(f"{name}: depth median {np.median(d):.2f} m, 5-95% {np.percentile(d, 5):.2f}-{np.percentile(d, 95):.2f} m")
    for name in ("lama", "omnieraser"):
        out = timed(name, {}, lambda m: m(clip, mask))
        if out is not None:
            assert (out[~mask] == rgb[~mask]).all() or name == "omnieraser"
    print("\nadapter          result")
    for name, text in results:
        print(f"{name:16s} {text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
