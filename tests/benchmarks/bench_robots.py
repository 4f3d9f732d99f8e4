"""Robots benchmarks: IK (seeded tracking against the batched solve), rendering per renderer and
size, compositing at 720p. Prints numbers and ratios against a baseline measured here."""

import time

import numpy as np
import pytest
import torch
from step_loop import run_steps

from embodiswap.robots.camera import PinholeCamera, look_at
from embodiswap.robots.composite import composite
from embodiswap.robots.ik import solve_poses, solve_trajectory
from embodiswap.robots.render import RobotRenderer, egl_status
from embodiswap.robots.robot import load_robot

torch.set_num_threads(1)


def _best_of(fn, repeats=3):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


@pytest.mark.parametrize("name", ["ur10_2f85", "panda"])
def test_bench_ik(name):
    robot = load_robot(name)
    rng = np.random.default_rng(0)
    n = 100
    q0 = robot.sample_joints(1, rng, shrink=0.5)[0]
    t = np.linspace(0, 1, n)[:, None]
    q = np.clip(q0 + 0.4 * np.sin(2 * np.pi * t + rng.uniform(0, 6, robot.dof)), *robot.joint_limits.T)
    targets = robot.fk(q)
    solve_trajectory(robot, targets[:3])  # warm-up: PyBullet client, torch kernels
    track = solve_trajectory(robot, targets)
    track_s = _best_of(lambda: solve_trajectory(robot, targets), repeats=2)
    batch_targets = robot.fk(robot.sample_joints(100, rng))
    batch_s = _best_of(lambda: solve_poses(robot, batch_targets), repeats=1)
    per_track, per_batch = track_s / n * 1000, batch_s / 100 * 1000
    print(f"\n[robots] IK {name}: seeded tracking {per_track:.2f} ms/frame ({track.method.count('track')}/{n} tracked, "
          f"{track.success_rate:.2f} valid); batched solve {per_batch:.2f} ms/pose (8 restarts, 32 for the rest); "
          f"tracking is {per_batch / per_track:.1f}x faster per frame")


@pytest.mark.parametrize("renderer", ["tiny"] + (["egl"] if egl_status().available else []))
def test_bench_render(renderer):
    robot = load_robot("ur10_2f85")
    q = np.array([0.3, -1.3, 1.4, -1.0, -1.57, 0.0])
    T_world_camera = look_at([1.3, 1.0, 1.0], [0.1, 0.1, 0.45])
    base = None
    for w, h in ((640, 480), (1280, 720), (1920, 1080)):
        cam = PinholeCamera.from_fov(w, h, 70.0)
        with RobotRenderer(robot, cam, renderer=renderer) as rr:
            rr.render(q, 0.05, np.eye(4), T_world_camera)
            s = _best_of(lambda: [rr.render(q + 0.01 * i, 0.05, np.eye(4), T_world_camera) for i in range(5)]) / 5
        base = base or s
        print(f"\n[robots] render {renderer} {w}x{h}: {s * 1000:.1f} ms/frame ({s / base:.2f}x the 640x480 time)"
              + (f"; {egl_status().note}" if renderer == "egl" else ""))


def test_bench_composite_720p():
    rng = np.random.default_rng(0)
    h, w = 720, 1280
    scene = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    scene_d = rng.uniform(0.5, 3, (h, w)).astype(np.float32)
    robot = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    mask = np.zeros((h, w), bool)
    mask[200:600, 300:900] = True
    robot_d = np.where(mask, rng.uniform(0.5, 3, (h, w)), np.inf).astype(np.float32)
    hard = _best_of(lambda: composite(scene, scene_d, robot, robot_d, mask), repeats=5)
    soft = _best_of(lambda: composite(scene, scene_d, robot, robot_d, mask, feather_px=3), repeats=5)
    copy = _best_of(lambda: scene.copy(), repeats=5)
    print(f"\n[robots] composite 1280x720: {hard * 1000:.1f} ms hard edges, {soft * 1000:.1f} ms feathered (3 px); "
          f"{hard / copy:.1f}x / {soft / copy:.1f}x a frame copy")


def _step_seconds(path, clip_id, step, settings) -> float:
    """One run of a pipeline step on a clip (its marker cleared first), seconds."""
    from embodiswap.storage.dataset import Dataset
    from embodiswap.tasks.base import StepJob, run_step
    from embodiswap.tasks.dag import step_module

    Dataset.open(path).clip(clip_id).clear_step(step)
    mod = step_module(step)
    job = StepJob(dataset=str(path), clip_id=clip_id, step=step, key=f"bench-{time.time_ns()}",
                  settings=settings.model_dump(mode="json"), source={"kind": "dataset"})
    t0 = time.perf_counter()
    run_step(job, mod.compute, mod.OUTPUTS)
    return time.perf_counter() - t0


def test_bench_ik_step_against_render(tmp_path):
    """The ik step (base placement, start configuration, the base screen on the image, the
    trajectory) against the render step on the same clips, in this process, the robot and its
    models loaded first and each step timed twice (best of), alternating: issue 11 wants IK no
    slower than rendering. Synthetic clips of the five actions (36 frames, 640x480, seed 5),
    annotation backends up to retarget, so the placement scores the true actor mask; with
    EMBODISWAP_BENCH_IK_DATASET (a dataset whose clips have their retarget step done, e.g. the
    kitchen clip run with the real-video backends) its clips instead."""
    import os

    from embodiswap.robots.ik import _solver
    from embodiswap.robots.placement import silhouette_model, workspace
    from embodiswap.storage.dataset import Dataset
    from embodiswap.tasks.robot_io import robot_for
    from embodiswap.tasks.settings import PipelineSettings

    given = os.environ.get("EMBODISWAP_BENCH_IK_DATASET")
    if given:
        path = tmp_path / "given.zarr"
        import shutil

        shutil.copytree(given, path)  # the steps are rerun on a copy
        settings = PipelineSettings.model_validate(dict(Dataset.open(path).attrs)["pipeline"])
        note = f"clips of {given}"
    else:
        from embodiswap.storage.sources.synthetic import SynthSettings, write_clips

        path = tmp_path / "syn.zarr"
        synth = SynthSettings(actions=["open", "close", "pour", "cut", "place"], clips=1, frames=36, size="640x480", seed=5)
        write_clips(Dataset.create(path), synth, progress=False)
        settings = PipelineSettings()
        run_steps(path, settings, last="render")
        note = "synthetic clips (5 actions, 36 frames, 640x480, seed 5; annotation backends)"
    robot = robot_for(settings.robot)
    workspace(robot), silhouette_model(robot), _solver(robot)  # the one-time loads, not the steps' work
    total = {"ik": 0.0, "render": 0.0}
    for cid in Dataset.open(path).clip_ids():
        best = {"ik": np.inf, "render": np.inf}
        for _ in range(2):
            for step in ("ik", "render"):
                best[step] = min(best[step], _step_seconds(path, cid, step, settings))
        for step in total:
            total[step] += best[step]
        print(f"\n[robots] {cid}: ik {best['ik']:.2f} s, render {best['render']:.2f} s ({best['ik'] / best['render']:.2f}x)")
    print(f"\n[robots] ik step against render step, {note}: {total['ik']:.1f} s against {total['render']:.1f} s "
          f"({total['ik'] / total['render']:.2f}x; goal at most 1.00)")
