"""Closed-loop rollouts in simulation: policies by name or model folder, trials, videos, Rerun recordings.

`rollout(...)` runs N seeded trials of one task with one policy (`robots.sim`: the scene library's
props with physics, the compositing's robot placement, the synthetic head camera) and returns
per-trial outcomes and the success rate. Each trial is written as a Rerun recording (the camera
frame, the robot, the asked-for and reached hand poses, the criterion over time) and, with
`video`, its frames go into one mp4.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from embodiswap.robots.sim.tasks import SIM_TASKS

POLICY_BASELINES = ("scripted", "no-motion")


class SimError(RuntimeError):
    """A rollout cannot start; the message names the input and the fix."""


def control_dt_s(task: str) -> float:
    """One policy step of a task: the labels' look-ahead for the action (seconds)."""
    from embodiswap.tasks.settings import LabelSettings

    return float(LabelSettings().lookahead_s[task])


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    den = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / den
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def load_policy(spec: str, task: str, device: str = "cpu"):
    """"scripted", "no-motion", or a model folder trained on `task` -> a closed-loop policy."""
    from embodiswap.robots.sim.policies import NoMotionPolicy, ScriptedPolicy

    if spec == "scripted":
        return ScriptedPolicy()
    if spec == "no-motion":
        return NoMotionPolicy()
    folder = Path(spec)
    if not folder.is_dir():
        raise SimError(f"--policy {spec!r} is neither scripted, no-motion nor a model folder; train one with "
                       f"embodiswap train --action {task} --out FOLDER")
    if not (folder / "config.json").is_file():
        raise SimError(f"{folder} has no config.json: it is not a model folder made by embodiswap train")
    from embodiswap.flows.policy import load_trained, resolve_device
    from embodiswap.models.policy.deploy import ModelPolicy
    from embodiswap.storage.policy_data import PolicyRunDir

    policy, config, _ = load_trained(PolicyRunDir(folder))
    trained_on = config.get("request", {}).get("action")
    if trained_on != task:
        raise SimError(f"{folder} was trained on action {trained_on!r}, not {task!r}: the paper trains one policy per action; "
                       f"pass a model trained with --action {task}")
    dt = config.get("lookahead_s")
    return ModelPolicy(policy, name=str(folder), device=resolve_device(device), control_dt_s=float(dt) if dt else None)


def _recording(path: Path, task: str, policy: str, seed: int, episode):
    import rerun as rr

    rec = rr.RecordingStream("embodiswap-sim", recording_id=f"{task}-{Path(policy).name}-{seed}")
    rec.save(str(path))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    cam = episode.camera
    rec.log("world/camera/image", rr.Pinhole(image_from_camera=cam.K, resolution=[cam.width, cam.height],
                                             camera_xyz=rr.ViewCoordinates.RDF), static=True)
    robot = episode.robot
    try:
        import rerun.urdf as rru

        urdf = str(robot.urdf.path)
        rec.log_file_from_path(urdf, entity_path_prefix="world/robot", static=True)
        tree = rru.UrdfTree.from_file_path(urdf, entity_path_prefix="world/robot")
        joints = {j.name: j for j in tree.joints()}
        Tb = episode.T_world_base
        rec.log("world/robot_base", rr.Transform3D(translation=Tb[:3, 3], mat3x3=Tb[:3, :3], parent_frame="tf#/world",
                                                   child_frame=tree.root_link().name), static=True)
    except Exception:  # a URDF the viewer cannot parse: the camera frames still show the robot
        joints = {}
    return rec, joints


def _log_step(rec, joints: dict, episode, obs, record, T_rel) -> None:
    import rerun as rr

    rec.set_time("step", sequence=obs.step)
    T_wc = episode.T_world_camera()
    rec.log("world/camera", rr.Transform3D(translation=T_wc[:3, 3], mat3x3=T_wc[:3, :3]))
    rec.log("world/camera/image/frame", rr.Image(obs.rgb).compress(jpeg_quality=85))
    Th = episode.T_world_hand
    rec.log("world/hand_reached", rr.Transform3D(translation=Th[:3, 3], mat3x3=Th[:3, :3]), rr.TransformAxes3D(0.06))
    if record is not None:
        Tt = record.T_world_hand_target
        rec.log("world/hand_asked", rr.Transform3D(translation=Tt[:3, 3], mat3x3=Tt[:3, :3]), rr.TransformAxes3D(0.04))
        rec.log("diagnostics/ik_error_mm", rr.Scalars(record.ik_error[0] * 1000))
    crit = episode.criterion()
    if np.isfinite(crit.value):
        rec.log(f"criterion/{crit.unit.replace(' ', '_')}", rr.Scalars(float(crit.value)))
    rec.log("criterion/success", rr.Scalars(float(crit.success)))
    for name, value in zip(episode.robot.joint_names, episode.q):
        j = joints.get(name)
        if j is not None:
            rec.log("world/robot", j.compute_transform(float(value)))


def rollout(task: str, policy: str, trials: int = 5, seed: int = 0, max_steps: int | None = None,
            video: str | None = None, record_dir: str | None = None, robot: str = "ur10_2f85",
            size: tuple[int, int] = (320, 240), demo_frames: int = 36, fps: float = 30.0, device: str = "cpu",
            progress: bool = True, on_trial=None) -> dict[str, Any]:
    """Run `trials` seeded trials (seeds seed, seed + 1, ...) of a task with a policy.

    Returns:
        {"task", "policy", "trials": [per-trial outcome], "successes", "success_rate", "wilson_95",
         "seconds", "timing": {part: seconds per step}}
    """
    from embodiswap.robots.sim.env import EpisodeSettings, SimEpisode
    from embodiswap.tasks.robot_io import robot_for
    from embodiswap.robots.sim.policies import run_trial
    from embodiswap.models.policy.trainer import device_problem

    if task not in SIM_TASKS:
        raise SimError(f"unknown task {task!r}; known: {', '.join(SIM_TASKS)} (embodiswap sim list)")
    if trials < 1:
        raise SimError(f"--trials must be at least 1, got {trials}")
    if max_steps is not None and max_steps < 1:
        raise SimError(f"--max-steps must be at least 1, got {max_steps} (leave it out for 3x the demonstration's steps)")
    if demo_frames < 2:
        raise SimError(f"--frames must be at least 2 (a demonstration needs a start and an end), got {demo_frames}")
    if not (np.isfinite(fps) and fps > 0):
        raise SimError(f"--fps must be a positive frame rate, got {fps}")
    if (problem := device_problem(device)) is not None:
        raise SimError(problem)
    pol = load_policy(policy, task, device)
    arm = robot_for(robot)  # loaded once per process: a zero-shot run calls this once per trial
    noise = 0.02 if task == "pour" else 0.0  # the paper's noisy pour location (the labels step's default)
    # one step spans the look-ahead the model's labels had (its dataset's), else the labels' default
    dt = getattr(pol, "control_dt_s", None) or control_dt_s(task)
    settings = EpisodeSettings(size=tuple(size), fps=fps, demo_frames=demo_frames, control_dt_s=dt,
                               location_noise_m=noise)
    frames_all: list[np.ndarray] = []
    results = []
    t0 = time.perf_counter()
    record_root = Path(record_dir) if record_dir else None
    for k in range(trials):
        s = seed + k
        ep = SimEpisode.create(task, s, arm, settings)
        rec = joints = None
        if record_root is not None:
            record_root.mkdir(parents=True, exist_ok=True)
            rec, joints = _recording(record_root / f"{task}-{Path(policy).name}-seed{s}.rrd", task, policy, s, ep)

        def on_step(obs, record, T_rel, ep=ep, rec=rec, joints=joints):
            if video:
                frames_all.append(obs.rgb)
            if rec is not None:
                _log_step(rec, joints, ep, obs, record, T_rel)

        try:
            res = run_trial(ep, pol, max_steps=max_steps, on_step=on_step)
        finally:
            ep.close()
            if rec is not None:
                rec.flush()
        results.append(res)
        if on_trial:
            on_trial(res)
        if progress:
            mark = "ok  " if res.success else "FAIL"
            print(f"  {task} {Path(policy).name} seed {s}: {mark} {res.steps} steps, {res.detail}"
                  + ("" if res.success else f" -- {res.reason}"), file=sys.stderr, flush=True)
    if video and frames_all:
        from embodiswap.storage.video import write_video

        write_video(video, np.stack(frames_all), fps=max(1.0, 1.0 / settings.control_dt_s))
    n_ok = sum(r.success for r in results)
    steps = max(1, sum(r.steps for r in results))
    timing: dict[str, float] = {}
    for r in results:
        for k2, v in r.timing.items():
            timing[k2] = timing.get(k2, 0.0) + v
    lo, hi = wilson_interval(n_ok, len(results))
    return {"task": task, "policy": policy if policy in POLICY_BASELINES else str(Path(policy)), "trials": [r.as_json() for r in results],
            "successes": n_ok, "n_trials": len(results), "success_rate": n_ok / len(results), "wilson_95": [round(lo, 3), round(hi, 3)],
            "seconds": round(time.perf_counter() - t0, 1), "timing_s_per_step": {k2: round(v / steps, 4) for k2, v in timing.items()},
            "robot": robot, "size": list(size), "control_dt_s": settings.control_dt_s}


def task_list() -> list[dict[str, str]]:
    """The simulated tasks with their success criteria."""
    from embodiswap.robots.sim import tasks as t

    crit = {
        "open": f"a drawer past {t.OPEN_DRAWER_FRACTION:.0%} of its travel or a door past {t.OPEN_DOOR_DEG:.0f} deg",
        "close": f"the cover touches its base (drawer within {t.CLOSED_DRAWER_M * 1000:.0f} mm, door within {t.CLOSED_DOOR_DEG} deg)",
        "pour": f"more than {t.POUR_FRACTION:.0%} of the pieces land in the vessel",
        "cut": f"the knife's edge passes through the food to within {t.CUT_EDGE_M * 1000:.0f} mm of the board",
        "place": "the object stands on the table with the target point under its base",
    }
    return [{"name": n, "mode": c.mode, "success": crit[n]} for n, c in SIM_TASKS.items()]


def dumps(data: Any) -> str:
    """JSON with non-finite floats as null."""
    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean(data), indent=2)
