"""Pipeline benchmarks (`make bench`): orchestration overhead, resume, and where the time goes.

- Overhead: the dataset flow (Prefect, threads runner, one worker so both sides run one step
  at a time) against a plain loop calling the same step functions on the same clips; the
  Prefect server is started before and its start reported separately. Goal: at most 1.10.
- Resume: a second run of the finished dataset against the first. Goal: at most 0.05.
- Throughput of the whole pipeline with the annotation backends, and each step's share.
Synthetic clips (exact ground truth); sizes from EMBODISWAP_BENCH_CLIPS / _FRAMES / _SIZE
(default 8 clips of 60 frames at 640x480, the issue's setting).
"""

from __future__ import annotations

import os
import shutil
import time

import pytest
from step_loop import run_steps

from embodiswap.storage.dataset import Dataset
from embodiswap.tasks.dag import STEP_NAMES
from embodiswap.tasks.settings import PipelineSettings

CLIPS = int(os.environ.get("EMBODISWAP_BENCH_CLIPS", 8))
FRAMES = int(os.environ.get("EMBODISWAP_BENCH_FRAMES", 60))
SIZE = os.environ.get("EMBODISWAP_BENCH_SIZE", "640x480")


def test_bench_flow(prefect_server, tmp_path):
    from embodiswap.flows.pipeline import dataset_flow
    from embodiswap.flows.prefect_env import quiet_prefect, task_runner
    from embodiswap.storage.sources.synthetic import SynthSettings, write_clips

    quiet_prefect(tmp_path / "prefect.log")
    actions = ["open", "close", "pour", "cut", "place"]
    synth = SynthSettings(actions=actions, clips=-(-CLIPS // len(actions)), frames=FRAMES, size=SIZE)
    base = tmp_path / "base.zarr"
    t0 = time.perf_counter()
    ids = write_clips(Dataset.create(base), synth, progress=False)
    ds = Dataset.open(base)
    for cid in ids[CLIPS:]:
        ds.delete_clip(cid)
    t_synth = time.perf_counter() - t0
    n_frames = CLIPS * FRAMES
    settings = PipelineSettings()
    loop_path, flow_path = tmp_path / "loop.zarr", tmp_path / "flow.zarr"
    shutil.copytree(base, loop_path)
    shutil.copytree(base, flow_path)

    # warm-up (imports, the robot's load and workspace, first PyBullet client) on a scratch copy,
    # so neither side of the ratio pays it
    warm = tmp_path / "warm.zarr"
    shutil.copytree(base, warm)
    wds = Dataset.open(warm)
    for cid in wds.clip_ids()[1:]:
        wds.delete_clip(cid)
    run_steps(warm, settings)
    t_loop = run_steps(loop_path, settings)
    entries = [{"clip_id": c, "source": {"kind": "dataset"}, "attrs": None} for c in Dataset.open(flow_path).clip_ids()]
    flow = dataset_flow.with_options(task_runner=task_runner("threads", 1))
    dump = settings.model_dump(mode="json")
    t0 = time.perf_counter()
    first = flow(dataset=str(flow_path), clips=entries, settings=dump)
    t_flow = time.perf_counter() - t0
    assert first["clip_states"]["done"] == CLIPS
    t0 = time.perf_counter()
    again = flow(dataset=str(flow_path), clips=entries, settings=dump)
    t_resume = time.perf_counter() - t0
    assert again["steps_ran"] == 0

    par_path = tmp_path / "par.zarr"
    shutil.copytree(base, par_path)
    t0 = time.perf_counter()
    dataset_flow.with_options(task_runner=task_runner("threads", 2))(dataset=str(par_path), clips=entries, settings=dump)
    t_par = time.perf_counter() - t0

    shares = {s: sum(c["steps"][s]["seconds"] for c in first["clips"].values()) for s in STEP_NAMES}
    total = sum(shares.values())
    print(f"\n== pipeline benchmark: {CLIPS} synthetic clips x {FRAMES} frames at {SIZE} (annotation backends) ==")
    print(f"Prefect server start (excluded from the ratios): {os.environ.get('EMBODISWAP_PREFECT_START_S', '?')} s")
    print(f"synthetic generation (not timed below): {t_synth:.1f} s, {n_frames / t_synth:.2f} frames/s")
    print(f"plain loop of the step functions : {t_loop:8.1f} s  (baseline)")
    print(f"dataset flow, threads x1         : {t_flow:8.1f} s  ratio {t_flow / t_loop:.3f}  (goal <= 1.10)")
    print(f"dataset flow, threads x2         : {t_par:8.1f} s  ratio {t_par / t_loop:.3f}")
    print(f"resume of the finished dataset   : {t_resume:8.1f} s  ratio {t_resume / t_flow:.3f}  (goal <= 0.05)")
    print(f"whole pipeline: {n_frames / t_flow:.2f} frames/s through the flow ({n_frames / t_loop:.2f} in the plain loop)")
    print("share of each step (seconds summed over clips):")
    for s, v in sorted(shares.items(), key=lambda kv: -kv[1]):
        print(f"  {s:9s} {v:7.2f} s  {100 * v / total:5.1f} %")
