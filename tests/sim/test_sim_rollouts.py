"""The closed loop: the scripted policy solves every task, no motion does not open, the CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from embodiswap.robots.robot import load_robot
from embodiswap.robots.sim.env import EpisodeSettings, SimEpisode
from embodiswap.robots.sim.policies import NoMotionPolicy, ScriptedPolicy, run_trial

DT = {"open": 0.2, "close": 0.2, "cut": 0.3, "place": 0.4, "pour": 0.5}


@pytest.fixture(scope="module")
def robot():
    torch.set_num_threads(1)
    return load_robot("ur10_2f85")


def _episode(robot, task, seed):
    return SimEpisode.create(task, seed, robot, EpisodeSettings(size=(160, 120), control_dt_s=DT[task]))


@pytest.mark.parametrize("task", ["open", "close", "pour", "cut", "place"])
def test_scripted_policy_succeeds(robot, task):
    ep = _episode(robot, task, 1)
    try:
        frames = []
        res = run_trial(ep, ScriptedPolicy(), on_step=lambda obs, rec, T: frames.append(obs.rgb))
    finally:
        ep.close()
    assert res.success, res.reason
    assert res.steps >= 1 and len(res.curve) == res.steps + 1 and len(frames) == res.steps + 1
    assert frames[0].shape == (120, 160, 3) and frames[0].std() > 5  # a real rendered scene
    assert res.reason == ""


def test_no_motion_does_not_open(robot):
    ep = _episode(robot, "open", 1)
    try:
        res = run_trial(ep, NoMotionPolicy(), max_steps=4)
    finally:
        ep.close()
    assert not res.success
    assert res.steps == 4 and "step limit (4)" in res.reason


def test_episode_observation_matches_training_inputs(robot):
    """Proprioception is the hand frame in the camera frame; the robot is in the frame."""
    ep = _episode(robot, "place", 2)
    try:
        obs = ep.observe()
        T_wc = ep.T_world_camera()
        np.testing.assert_allclose(T_wc @ obs.T_camera_hand, ep.T_world_hand, atol=1e-9)
        assert obs.location_camera[2] > 0.1  # the target point, in front of the camera
        # the robot is drawn: rendering the scene alone differs where the arm is
        rgb_robot, _, mask = ep.renderer.render(ep.q, ep.aperture_m, ep.T_world_base, T_wc)
        assert mask.sum() > 200
        # the start reached the demonstration's grasp (within IK tolerance plus the grasp offset)
        assert ep.placement_report["start_ik_error_mm"] < 1.0
        # where the episode began, as labels/start holds it: the hand's start in the camera frame
        np.testing.assert_allclose(obs.start_camera, obs.T_camera_hand[:3, 3], atol=1e-6)
    finally:
        ep.close()


def test_start_point_stays_in_the_world_while_the_hand_moves(robot):
    ep = _episode(robot, "open", 1)
    try:
        start = ep.T_world_hand[:3, 3].copy()
        policy = ScriptedPolicy()
        policy.reset(ep)
        for _ in range(3):
            ep.step(ep.T_world_hand @ policy.act(ep.observe()))
        obs = ep.observe()
        assert np.linalg.norm(ep.T_world_hand[:3, 3] - start) > 0.005  # the hand moved
        np.testing.assert_allclose(ep.T_world_camera() @ np.append(obs.start_camera, 1.0), np.append(start, 1.0), atol=1e-6)
    finally:
        ep.close()


@pytest.mark.parametrize("task", ["place", "pour"])
def test_collision_bodies_are_not_drawn(robot, task):
    """The task's collision-only bodies (table, disc, vessel, cup, pieces) never reach the camera:
    PyBullet would draw them from their collision shapes with a checker texture over the scene's
    own visuals, a look the demonstrations never have."""
    from embodiswap.robots.camera import render

    ep = _episode(robot, task, 3)
    try:
        _, _, seg = render(ep.client, ep.camera, ep.T_world_camera(), **ep.lighting)
        t = ep.task
        hidden = {t.table, getattr(t, "disc", -2), getattr(t, "vessel", -2), getattr(t, "cup", -2), *getattr(t, "pieces", [])}
        seen = set(np.unique(seg).tolist())
        assert not (seen & hidden), f"collision-only bodies drawn: {seen & hidden}"
        assert len(seen - {-1}) >= 2  # the scene's own visuals are still there
    finally:
        ep.close()


def test_label_lookahead_of_the_training_clips():
    """A model records its labels' look-ahead, in seconds, so the closed loop steps at that period."""
    from embodiswap.flows.policy import label_lookahead_s
    from embodiswap.storage.policy_data import LabelledClip

    def clip(k, fps):
        z = np.zeros((0, 3))
        return LabelledClip("c", "place", "synthetic", np.eye(3), z, z, z, z, z, k, "target", fps)

    assert label_lookahead_s([clip(12, 30.0), clip(24, 60.0)]) == pytest.approx(0.4)
    assert label_lookahead_s([clip(12, 30.0), clip(6, 30.0)]) is None  # mixed: the caller must choose
    assert label_lookahead_s([]) is None


def test_sim_cli_list_and_rollout(tmp_path):
    exe = [sys.executable, "-m", "embodiswap.flows.cli"]
    out = subprocess.run(exe + ["sim", "list", "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["tasks"] == ["open", "close", "pour", "cut", "place"]
    out = subprocess.run(exe + ["sim", "rollout", "--task", "cut", "--policy", "scripted", "--trials", "1", "--size", "160x120",
                                "--record", str(tmp_path / "rec"), "--video", str(tmp_path / "cut.mp4"), "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["success_rate"] == 1.0 and data["trials"][0]["success"]
    assert (tmp_path / "cut.mp4").stat().st_size > 1000
    assert list((tmp_path / "rec").glob("cut-scripted-seed0.rrd"))
    bad = subprocess.run(exe + ["sim", "rollout", "--task", "fly", "--policy", "scripted"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "unknown task 'fly'" in bad.stderr and "Traceback" not in bad.stderr
    bad = subprocess.run(exe + ["sim", "rollout", "--task", "open", "--policy", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "not a model folder" in bad.stderr


@pytest.mark.parametrize("extra, says", [
    (["--fps", "0"], "--fps must be a positive frame rate"),
    (["--frames", "1"], "--frames must be at least 2"),
    (["--max-steps", "0"], "--max-steps must be at least 1"),
    (["--device", "nonsense"], "--device nonsense: not a device"),
])
def test_sim_rollout_refuses_bad_options(extra, says, tmp_path):
    """Bad numbers and devices exit 2 with the option named, before any trial (they used to end in a
    ZeroDivisionError traceback, or run trials of no steps)."""
    from embodiswap.flows.cli import main

    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["sim", "rollout", "--task", "open", "--policy", "scripted", "--record", str(tmp_path / "rec"), *extra])
    assert code == 2 and says in err.getvalue() and "Traceback" not in err.getvalue()
    assert not (tmp_path / "rec").exists()
