"""The small version of each fault of `make faults` (tests/faults/campaign.py), seconds each:
bad inputs leave the dataset as it was, the run lock, damaged chunks found and repaired, a
failed step keeps its first reason."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from embodiswap.flows.cli import main
from embodiswap.storage.dataset import DamagedArrayError, Dataset, DatasetLocked, dataset_lock, lock_holder

sys.path.insert(0, str(Path(__file__).parent))
from faultlib import tree_hash  # noqa: E402


@pytest.fixture()
def small_ds(tmp_path) -> Path:
    """A 2-clip synthetic dataset (4 frames at 64x48) with a done marker on ingest and on a fake step."""
    from embodiswap.storage.sources.synthetic import SynthSettings, write_clips

    path = tmp_path / "small.zarr"
    ds = Dataset.create(path, attrs={"robot": "ur10_2f85"})
    for cid in write_clips(ds, SynthSettings(actions=["open", "cut"], frames=4, size="64x48"), progress=False):
        ds.clip(cid).mark_step("ingest", key="ingest-k", status="done")
        ds.clip(cid).write_array("labels/valid", np.ones(4, bool))
        ds.clip(cid).mark_step("labels", key="labels-k", status="done")
    return path


BAD = [
    (["--fov-deg", "0", "--source", "video", "--video", "{tmp}"], "between 1 and 179"),
    (["--size", "100000x3"], "8192"),
    (["--actions", "juggle"], "juggle"),
    (["--set", "labels.lookahead_s.open=1e309"], "finite"),
    (["--set", "labels.lookahead_s.open=NaN"], "finite"),
    (["--set", "render.no_such_setting=1"], "no_such_setting"),
    (["--set", "render.feather_px=abc"], "render.feather_px: Input should be a valid integer"),
    (["--backend", "hands=mediapipe", "--set", "hands.options.crop_whn=missing"], "has no option 'crop_whn'; its options: model_path"),
    (["--backend", "hands=mediapipe", "--set", "hands.options.max_finger_angle_deg=500"], "max_finger_angle_deg must be in (0, 180]"),
    (["--backend", "inpaint=temporal", "--set", "inpaint.options.max_sources=many"], "option 'max_sources' must be int, not 'many'"),
    # adapters that load weights: checked without loading, before anything is written
    (["--backend", "depth=depth-anything"], "needs the local weight folder in the setting 'model_dir'"),
    (["--backend", "inpaint=lama", "--set", "inpaint.options.checkpoint={tmp}/big-lama.pt"], "big-lama.pt' given as 'checkpoint' does not exist"),
    (["--backend", "segment=sam2", "--set", "segment.options.mode=bogus"], "mode must be one of"),
    (["--robot", "ur11_fancy"], "ur11_fancy"),
    (["--frames", "100000000"], "GiB"),
]


@pytest.mark.parametrize("extra,words", BAD, ids=[" ".join(b[0])[:40] for b in BAD])
def test_bad_input_leaves_every_file_of_the_dataset_as_it_was(small_ds, tmp_path, capsys, extra, words):
    before = tree_hash(small_ds)
    extra = [e.replace("{tmp}", str(tmp_path)) for e in extra]
    rc = main(["run", "--out", str(small_ds), "--frames", "4", "--size", "64x48", *extra])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and "Traceback" not in err, err
    assert "pydantic" not in err and "[type=" not in err, err  # in our words
    assert tree_hash(small_ds) == before


def test_a_bad_thread_count_in_the_environment_is_refused_before_anything(small_ds, capsys, monkeypatch):
    before = tree_hash(small_ds)
    monkeypatch.setenv("EMBODISWAP_CPU_WORKERS", "abc")
    rc = main(["run", "--out", str(small_ds), "--frames", "4", "--size", "64x48", "--backend", "hands=mediapipe,segment=grabcut"])
    err = capsys.readouterr().err
    assert rc == 2 and "EMBODISWAP_CPU_WORKERS must be a whole number of at least 1" in err and "Traceback" not in err, err
    assert tree_hash(small_ds) == before


def test_out_that_is_a_file_or_unwritable_is_refused_before_anything(tmp_path, capsys):
    f = tmp_path / "x.zarr"
    f.write_text("hello")
    assert main(["run", "--out", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err and f.read_text() == "hello"
    assert main(["run", "--out", "/proc/embodiswap-nowhere/x.zarr"]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_lock_names_its_holder_and_a_killed_holders_lock_is_cleared(small_ds):
    code = ("import sys, time; from embodiswap.storage.dataset import dataset_lock\n"
            "with dataset_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)\n")
    child = subprocess.Popen([sys.executable, "-c", code, str(small_ds)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "held"
        with pytest.raises(DatasetLocked, match=rf"PID {child.pid} on .* since 20"):
            with dataset_lock(small_ds, wait_s=0.6, poll_s=0.2):
                pass
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert lock_holder(small_ds)["pid"] == child.pid  # the record is left behind: stale
    notes = []
    with dataset_lock(small_ds, note=notes.append) as mine:
        assert mine["pid"] == os.getpid() and lock_holder(small_ds)["pid"] == os.getpid()
    assert len(notes) == 1 and f"PID {child.pid}" in notes[0] and "stale" in notes[0]
    assert lock_holder(small_ds) is None


def test_damaged_and_missing_chunks_are_found_named_and_repaired(small_ds, capsys):
    from embodiswap.flows.commands.run import repair_damaged

    ds = Dataset.open(small_ds)
    bad, good = ds.clip_ids()
    rgb = small_ds / "clips" / bad / "source" / "rgb"
    chunk = sorted(rgb.glob("c.*"))[0]
    blob = bytearray(chunk.read_bytes())
    blob[len(blob) // 2] ^= 0x40
    chunk.write_bytes(bytes(blob))
    (small_ds / "clips" / good / "labels" / "valid" / "c.0").unlink()
    with pytest.raises(DamagedArrayError, match=rf"clip '{bad}': array 'source/rgb' is damaged: chunk c\.0\.0\.0\.0 .*checksum"):
        ds.clip(bad).read_array("source/rgb")
    with pytest.raises(DamagedArrayError, match=rf"clip '{good}': array 'labels/valid' .* is missing"):
        ds.clip(good).read_array("labels/valid")
    assert main(["info", str(small_ds), "--verify", "--json"]) == 1
    found = {(p["clip"], p["array"], p["step"]) for p in json.loads(capsys.readouterr().out)["verify"]}
    assert found == {(bad, "source/rgb", "ingest"), (good, "labels/valid", "labels")}
    plan = repair_damaged(small_ds, [{"clip_id": c, "source": {"kind": "synthetic"}} for c in (bad, good)], say=lambda m: None)
    assert plan == {bad: ["ingest"], good: ["labels"]}
    assert set(ds.clip(bad).steps()) == {"labels"} and set(ds.clip(good).steps()) == {"ingest"}


def test_a_failed_step_keeps_its_first_reason(small_ds):
    from embodiswap.tasks.base import StepFailed, StepJob, run_step

    cid = Dataset.open(small_ds).clip_ids()[0]
    job = StepJob(dataset=str(small_ds), clip_id=cid, step="render", key="render-k", settings={})

    def first(ctx):
        raise ValueError("the URDF's mesh is gone")

    def derived(ctx):
        ctx.read("render/rgb")

    with pytest.raises(StepFailed):
        run_step(job, first, "render")
    with pytest.raises(StepFailed):
        run_step(job, derived, "render")
    m = Dataset.open(small_ds).clip(cid).step("render")
    assert m.status == "failed" and m.reason == "ValueError: the URDF's mesh is gone"
    assert m.error["repeats"] == 2 and "has no array" in m.error["latest"]["message"]


def test_a_step_missing_its_input_names_the_nearest_failed_upstream_step(small_ds):
    from embodiswap.tasks.base import StepFailed, StepJob, run_step
    from embodiswap.tasks.dag import STEP_NAMES, ancestors, upstream

    up = ancestors("labels")
    assert up[:len(upstream("labels"))] == upstream("labels") and up[:2] == ("retarget", "ik")  # nearest first
    assert set(up) == set(STEP_NAMES[:STEP_NAMES.index("labels")])  # labels needs every step before it
    cid = Dataset.open(small_ds).clip_ids()[0]
    clip = Dataset.open(small_ds).clip(cid)
    clip.mark_step("hands", key="h", status="failed", reason="no hand model")
    clip.mark_step("retarget", key="r", status="failed", reason="degenerate palm")
    job = StepJob(dataset=str(small_ds), clip_id=cid, step="labels", key="labels-k2", settings={})
    with pytest.raises(StepFailed, match="upstream step retarget failed: degenerate palm"):
        run_step(job, lambda ctx: ctx.read("nothing/here"), "")


def test_disk_full_leaves_the_dataset_intact_and_a_write_with_space_succeeds(small_ds):
    """A writer whose files may not grow past 20 kB (RLIMIT_FSIZE, as a full disk): the write fails
    with EFBIG, nothing half-written is visible, every earlier file is as it was."""
    cid = Dataset.open(small_ds).clip_ids()[0]
    code = ("import resource, signal, sys, numpy as np\n"
            "from embodiswap.storage.dataset import Dataset\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))\n"
            "clip = Dataset.open(sys.argv[1]).clip(sys.argv[2])\n"
            "try:\n"
            "    clip.write_array('scratch/noise', np.random.default_rng(0).random((4, 48, 64)).astype('float32'))\n"
            "except OSError as exc:\n"
            "    print('errno', exc.errno); sys.exit(3)\n")
    before = tree_hash(small_ds)
    p = subprocess.run([sys.executable, "-c", code, str(small_ds), cid], capture_output=True, text=True, timeout=120)
    assert p.returncode == 3 and "errno 27" in p.stdout, p.stdout + p.stderr  # EFBIG
    assert tree_hash(small_ds) == before
    clip = Dataset.open(small_ds).clip(cid)
    assert not clip.has_array("scratch/noise")
    clip.write_array("scratch/noise", np.zeros((4, 48, 64), np.float32))
    assert Dataset.open(small_ds).verify() == {}


@pytest.mark.parametrize("how", ["watchdog", "pdeathsig"])
def test_a_guarded_child_dies_with_its_sigkilled_parent(how):
    """What keeps Prefect's embedded server from outliving a killed run (flows.prefect_env)."""
    import psutil

    child = ("import os, time\n"
             "from embodiswap.flows import prefect_env as pe\n"
             + ("pe.watch_parent(os.getppid(), interval_s=0.2, grace_s=1)\n" if how == "watchdog" else "")
             + "time.sleep(60)\n")
    parent = ("import subprocess, sys, time\n"
              "from embodiswap.flows.prefect_env import die_with_parent_preexec\n"
              f"kw = {{'preexec_fn': die_with_parent_preexec()}} if {how == 'pdeathsig'!r} else {{}}\n"
              f"p = subprocess.Popen([sys.executable, '-c', {child!r}], **kw)\n"
              "print(p.pid, flush=True); time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True)
    pid = int(proc.stdout.readline())
    time.sleep(1.0)
    assert psutil.pid_exists(pid)
    proc.kill()
    proc.wait()
    deadline = time.time() + 15
    while time.time() < deadline:
        try:
            if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE:
                break
        except psutil.NoSuchProcess:
            break
        time.sleep(0.2)
    else:
        os.kill(pid, signal.SIGKILL)
        pytest.fail(f"the child {pid} outlived its killed parent ({how})")
