"""The dataset flow end to end on synthetic clips: outputs, resume, partial recompute, faults."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from embodiswap.robots.geometry import apply_label
from embodiswap.storage.dataset import Dataset
from embodiswap.tasks.dag import STEP_NAMES
from embodiswap.tasks.inspect import recording_path

ARGS = ["--robot", "ur10_2f85", "--source", "synthetic", "--actions", "open,pour", "--clips", "1",
        "--frames", "20", "--size", "160x120", "--seed", "3"]
EXE = str(Path(sys.executable).parent / "embodiswap")


def run_cli(out: Path, *extra: str, check: bool = True) -> dict:
    proc = subprocess.run([EXE, "run", "--out", str(out), *ARGS, *extra, "--json"], capture_output=True, text=True,
                          env={**os.environ}, timeout=900)
    if check and proc.returncode != 0:
        raise AssertionError(f"embodiswap run failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout[proc.stdout.index("{"):])


@pytest.fixture(scope="module")
def finished(prefect_server, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("run") / "r.zarr"
    return out, run_cli(out)


def arrays_of(ds: Dataset) -> dict[str, np.ndarray]:
    return {f"{c}/{n}": ds.clip(c).read_array(n) for c in ds.clip_ids() for n in ds.clip(c).array_names()}


def test_run_makes_every_output(finished):
    out, summary = finished
    assert summary["clip_states"] == {"done": 2, "failed": 0, "partial": 0}
    ds = Dataset.open(out)
    assert len(ds.clip_ids()) == 2
    for cid in ds.clip_ids():
        clip = ds.clip(cid)
        assert clip.read_array("composite/rgb").shape == (20, 120, 160, 3)
        assert clip.read_array("labels/relative_pose").shape == (20, 9)
        assert clip.read_array("labels/proprio").shape == (20, 4, 4)
        assert clip.read_array("labels/location").shape == (20, 3)
        assert recording_path(out, cid).stat().st_size > 10_000
        assert all(m.status == "done" for m in clip.steps().values())
        # the robot is drawn where the hand was: robot pixels in the composite differ from the background
        mask = clip.read_array("render/mask")
        assert mask.any()
        comp, bg = (clip.read_array(n).astype(np.int16) for n in ("composite/rgb", "inpaint/rgb"))
        # outside the robot the composite is the background (up to the lossy image codec), inside it is not
        assert np.abs(comp[~mask] - bg[~mask]).mean() < 2.0
        assert np.abs(comp[mask] - bg[mask]).mean() > 10.0
        # the yield a user reads: of the frames with a hand now and at the look-ahead (inside the clip)
        hand, lab = clip.read_array("retarget/valid"), clip.read_array("labels/valid")
        k, n = clip.attrs["labels_lookahead_frames"], np.arange(20)
        can = (n + k < 20) & hand & hand[np.minimum(n + k, 19)]
        assert clip.attrs["labels_possible_frames"] == int(can.sum()) > 0
        assert clip.attrs["labels_valid_of_possible"] == float(lab[can].mean()) and not lab[~can].any()
        assert clip.attrs["ik_valid_of_hand_frames"] == float(clip.read_array("ik/valid")[hand].mean())


def test_quality_is_exact_with_annotation_backends(finished):
    _, summary = finished
    for cid, c in summary["clips"].items():
        q = c["quality"]
        assert q["gripper_pos_err_mm"] == 0.0 and q["gripper_rot_err_deg"] == 0.0, cid
        # IK at the true pose is solved afresh (batch, not tracked): within the 1 mm bound, not bit-equal
        assert q["robot_mask_iou"] > 0.99, cid
        # the true background is stored with the dataset's lossy image codec and re-encoded once
        assert q["inpaint_psnr_db"] > 40, cid


def test_labels_apply_to_the_current_pose_give_the_future_pose(finished):
    out, _ = finished
    ds = Dataset.open(out)
    for cid in ds.clip_ids():
        clip = ds.clip(cid)
        k = clip.attrs["labels_lookahead_frames"]
        rel, valid = clip.read_array("labels/relative_pose"), clip.read_array("labels/valid")
        Tw = clip.read_array("hands/camera_pose") @ clip.read_array("retarget/gripper_pose")
        assert valid.any()
        for n in np.flatnonzero(valid):
            np.testing.assert_allclose(apply_label(Tw[n], rel[n].astype(np.float64)), Tw[n + k], atol=2e-4)
        assert not valid[-k:].any()  # the future lies beyond the clip


def test_second_run_recomputes_nothing(finished):
    out, _ = finished
    again = run_cli(out)
    assert again["steps_ran"] == 0
    assert again["steps_cached"] == 2 * len(STEP_NAMES)


def test_a_run_with_only_out_continues_the_dataset_as_it_was_made(finished, tmp_path):
    """Options not given come from the dataset's recorded request, not from the defaults (which
    would add the five default synthetic actions, or run `existing` clips with other backends)."""
    out, first = finished
    copy = tmp_path / "copy.zarr"
    shutil.copytree(out, copy)
    for extra in ([], ["--source", "existing"]):
        proc = subprocess.run([EXE, "run", "--out", str(copy), *extra, "--json"], capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "continuing" in proc.stderr and "the request it was made with" in proc.stderr
        summary = json.loads(proc.stdout[proc.stdout.index("{"):])
        assert sorted(summary["clips"]) == sorted(first["clips"])  # the same clips, no new default ones
        assert summary["steps_ran"] == 0 and summary["steps_cached"] == 2 * len(STEP_NAMES)


def test_changing_one_setting_recomputes_only_its_dependents(finished, tmp_path):
    out, _ = finished
    copy = tmp_path / "copy.zarr"
    shutil.copytree(out, copy)
    summary = run_cli(copy, "--set", "render.feather_px=2")
    # blend and what depends on it (labels, which need a valid composite; quality, inspect), per
    # clip; nothing upstream
    assert summary["steps_ran"] == 2 * 4
    assert summary["steps_cached"] == 2 * (len(STEP_NAMES) - 4)


def test_a_robot_at_the_camera_leaves_neither_composite_nor_label(finished, tmp_path):
    """render.min_camera_distance_m: a posed frame whose robot comes nearer the camera than it is
    no valid composite and gets no label (reason "robot at the camera now"), and the frames it
    refuses still count among those that can have a label."""
    from embodiswap.tasks.labels import REASONS

    out, _ = finished
    copy = tmp_path / "copy.zarr"
    shutil.copytree(out, copy)
    before = {c: (Dataset.open(out).clip(c).read_array("labels/valid"), Dataset.open(out).clip(c).read_array("composite/valid"))
              for c in Dataset.open(out).clip_ids()}
    run_cli(copy, "--set", "render.min_camera_distance_m=100")  # every robot pixel is nearer than 100 m
    ds = Dataset.open(copy)
    code = REASONS.index("robot at the camera now")
    for c in ds.clip_ids():
        clip = ds.clip(c)
        labelled, composed = before[c]
        assert composed.any() and labelled.any()
        assert not clip.read_array("composite/valid").any() and not clip.read_array("labels/valid").any()
        assert clip.attrs["blend_robot_at_camera_frames"] == np.flatnonzero(composed).tolist()
        reason = clip.read_array("labels/reason")
        assert (reason[labelled] == code).all()  # the labelled frames lost theirs to the check
        assert clip.attrs["labels_possible_frames"] >= int(labelled.sum()) and clip.attrs["labels_valid_of_possible"] == 0.0


def test_corrupt_source_fails_alone(prefect_server, tmp_path):
    """A dataset made by the synthetic source, one clip's frames corrupted before the run."""
    from embodiswap.storage.sources.synthetic import SynthSettings, write_clips

    path = tmp_path / "corrupt.zarr"
    bad, good = write_clips(Dataset.create(path), SynthSettings(actions=["open", "place"], frames=8, size="160x120"), progress=False)
    chunk = next(p for p in sorted((path / "clips" / bad / "source" / "rgb").rglob("*")) if p.is_file() and p.name != "zarr.json")
    chunk.write_bytes(b"not a chunk" * 10)
    proc = subprocess.run([EXE, "run", "--out", str(path), "--source", "existing", "--json"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]  # failures are reported, not fatal, without --strict
    summary = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert summary["clips"][bad]["state"] == "failed"
    assert summary["clips"][bad]["failed_step"] == "ingest"
    assert summary["clips"][good]["state"] == "done"
    info = subprocess.run([EXE, "info", str(path), "--json"], capture_output=True, text=True, timeout=300)
    reported = json.loads(info.stdout)
    row = next(c for c in reported["clips"] if c["id"] == bad)
    assert row["steps"]["ingest"]["status"] == "failed" and row["steps"]["ingest"]["reason"]
    strict = subprocess.run([EXE, "run", "--out", str(path), "--source", "existing", "--strict"], capture_output=True, text=True, timeout=900)
    assert strict.returncode == 1


def test_sigkill_mid_run_then_resume_equals_uninterrupted(finished, tmp_path):
    out, _ = finished
    killed = tmp_path / "killed.zarr"
    proc = subprocess.Popen([EXE, "run", "--out", str(killed), *ARGS, "--json"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 600
    try:
        while time.time() < deadline:  # kill once some, but not all, steps are done
            if killed.exists():
                try:
                    ds = Dataset.open(killed, mode="r")
                    done = sum(m.status == "done" for c in ds.clip_ids() for m in ds.clip(c).steps().values())
                except Exception:
                    done = 0
                if done >= 4:
                    break
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    ds = Dataset.open(killed, mode="r")
    done = sum(m.status == "done" for c in ds.clip_ids() for m in ds.clip(c).steps().values())
    assert 0 < done < 2 * len(STEP_NAMES), "the kill should land mid-run"
    summary = run_cli(killed)
    assert summary["clip_states"]["done"] == 2
    assert summary["steps_cached"] >= done - 1
    ref, got = arrays_of(Dataset.open(out)), arrays_of(Dataset.open(killed))
    assert ref.keys() == got.keys()
    for name in ref:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)


def test_dask_runner_processes_a_clip(prefect_server, tmp_path):
    """The same DAG on a local Dask cluster (worker processes), through prefect-dask."""
    out = tmp_path / "dask.zarr"
    proc = subprocess.run([EXE, "run", "--out", str(out), "--source", "synthetic", "--actions", "place", "--frames", "6",
                           "--size", "96x72", "--runner", "dask", "--workers", "2", "--json"],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert summary["clip_states"]["done"] == 1, summary
