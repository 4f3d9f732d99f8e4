"""The train and evaluate flows on a small flow-made synthetic dataset: the loss falls, the split is
by clip, evaluation reproduces numbers computed by hand, a killed run resumes, reports are honest."""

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
import torch

from embodiswap.flows.cli import main
from embodiswap.flows.commands import evaluate as evaluate_cmd
from embodiswap.flows.commands import train as train_cmd
from embodiswap.flows.policy import TrainingError, TrainRequest, make_frames, load_trained, read_clips, split_clips
from embodiswap.models.policy.policy import TrainSettings
from embodiswap.storage.dataset import Dataset
from embodiswap.storage.policy_data import PolicyRunDir

EXE = str(Path(sys.executable).parent / "embodiswap")
SMALL = {"backbone": "vjepa-tiny", "probe_dim": 64}
EPOCHS, BATCH = 3, 8


def train(data: Path, out: Path, epochs: int = EPOCHS, action: str = "open", **kw) -> dict:
    req = TrainRequest(data=str(data), action=action, out=str(out), **{**SMALL, **kw})
    return train_cmd.execute(req, TrainSettings(epochs=epochs, batch_size=BATCH))


def cli_args(data: Path, out: Path, epochs: int = EPOCHS) -> list[str]:
    return [EXE, "train", "--data", str(data), "--action", "open", "--out", str(out), "--backbone", "vjepa-tiny",
            "--probe-dim", "64", "--epochs", str(epochs), "--batch-size", str(BATCH), "--threads", "1"]


@pytest.fixture(scope="module")
def trained(policy_dataset, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("model") / "m"
    return out, train(policy_dataset, out)


def test_training_loss_falls_and_files_are_written(trained):
    out, summary = trained
    hist = json.loads((out / "history.json").read_text())
    steps = summary["steps"]
    assert summary["epochs"] == EPOCHS and steps == EPOCHS * hist["steps_per_epoch"] == len(hist["step_loss"])
    last_epoch = hist["step_loss"][-hist["steps_per_epoch"]:]
    # the last epoch's mean training loss is below the first step's and below the first epoch's mean
    assert np.mean(last_epoch) < hist["step_loss"][0]
    assert hist["epochs"][-1]["train_l1"] < hist["epochs"][0]["train_l1"]
    assert all(e["held_out_l1"] is not None for e in hist["epochs"])
    for name in ("config.json", "split.json", "checkpoint.pt", "model.pt", "loss.png", "train.rrd", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "train.rrd").stat().st_size > 1000
    ck = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ck["epoch"] == EPOCHS and set(ck) >= {"model", "optimizer", "scheduler", "rng", "epoch", "history"}
    assert ck["scheduler"]["last_epoch"] == steps
    # the cosine schedule ends at the paper's final learning rate
    assert ck["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-7, rel=1e-3)


def test_split_is_by_clip(trained, policy_dataset):
    out, summary = trained
    split = json.loads((out / "split.json").read_text())
    ds = Dataset.open(policy_dataset, mode="r")
    open_clips = sorted(c for c in ds.clip_ids() if ds.clip(c).info.action == "open")
    assert sorted(split["train"] + split["held_out"]) == open_clips
    assert not set(split["train"]) & set(split["held_out"]) and len(split["held_out"]) >= 1
    # every held-out sample comes from a held-out clip, every training sample from a training clip
    policy, _, _ = load_trained(PolicyRunDir(out))
    held = make_frames(policy, read_clips(str(policy_dataset), split["held_out"]), train=False, seed=0)
    tr = make_frames(policy, read_clips(str(policy_dataset), split["train"]), train=True, seed=0)
    assert {held[i]["clip_id"] for i in range(len(held))} == set(split["held_out"])
    assert {tr[i]["clip_id"] for i in range(len(tr))} == set(split["train"])
    assert summary["held_out_frames"] == len(held) and summary["train_frames"] == len(tr)
    # deterministic and independent of the listing order; one clip cannot be split
    assert split_clips(open_clips[::-1], 0.2, 0, "open") == {"train": split["train"], "held_out": split["held_out"]}
    with pytest.raises(TrainingError, match="at least 2"):
        split_clips(open_clips[:1], 0.2, 0, "open")


def _by_hand(pred: np.ndarray, target: np.ndarray) -> tuple[float, float, float]:
    """The three errors written out independently of models/policy."""
    trans = float(np.mean(np.sqrt(((pred[:, :3] - target[:, :3]) ** 2).sum(1))))
    rot = float(np.mean(np.abs(pred[:, 3:] - target[:, 3:])))

    def mat(d6):
        a, b = d6[:3], d6[3:]
        x = a / np.linalg.norm(a)
        y = b - x * (x @ b)
        y = y / np.linalg.norm(y)
        return np.stack([x, y, np.cross(x, y)], 1)

    angles = []
    for p, t in zip(pred, target):
        R = mat(p[3:]).T @ mat(t[3:])
        angles.append(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    return trans, rot, float(np.mean(angles))


def test_evaluate_constant_predictor_reproduces_hand_numbers(trained, policy_dataset, tmp_path):
    out, _ = trained
    model = tmp_path / "const"
    shutil.copytree(out, model)
    const = np.array([0.01, -0.02, 0.03, 0.9, 0.1, 0.0, -0.1, 0.95, 0.05])
    weights = torch.load(model / "model.pt", weights_only=True)
    weights["model"]["probe.head.weight"].zero_()  # the head ignores its input: the policy predicts `const`
    weights["model"]["probe.head.bias"].copy_(torch.tensor(const))
    torch.save(weights, model / "model.pt")
    result = evaluate_cmd.execute(str(policy_dataset), str(model))

    split = json.loads((model / "split.json").read_text())
    ds = Dataset.open(policy_dataset, mode="r")

    def labels(ids):
        return np.concatenate([ds.clip(c).read_array("labels/relative_pose")[ds.clip(c).read_array("labels/valid")] for c in ids]).astype(np.float64)

    target, train_labels = labels(split["held_out"]), labels(split["train"])
    n = len(target)
    got = result["results"]["open"]
    expect = {
        "model": _by_hand(np.tile(const, (n, 1)), target),
        "no_motion": _by_hand(np.tile([0, 0, 0, 1, 0, 0, 0, 1, 0.0], (n, 1)), target),
        "train_mean": _by_hand(np.tile(train_labels.mean(0), (n, 1)), target),
    }
    for key, (t, r, d) in expect.items():
        assert got[key]["n"] == n == result["frames"]
        assert got[key]["translation_m"] == pytest.approx(t, abs=1e-6), key
        assert got[key]["rotation_6d_l1"] == pytest.approx(r, abs=1e-6), key
        assert got[key]["rotation_deg"] == pytest.approx(d, abs=1e-4), key
    md = (model / "eval.md").read_text()
    assert f"{expect['model'][0]:.3f} / {expect['model'][1]:.3f} / {expect['model'][2]:.1f}" in md
    assert "no motion" in md and "train mean" in md


def test_reports_say_random_weights_and_synthetic_data(trained, policy_dataset, capsys):
    out, summary = trained
    assert summary["honesty"] == "random weights, synthetic data"
    assert main(["evaluate", "--data", str(policy_dataset), "--model", str(out)]) == 0
    text = capsys.readouterr().out
    assert "random weights" in text and "RANDOM" in text and "data: synthetic" in text
    assert "| no motion |" in text and "| train mean |" in text
    assert main(["evaluate", "--data", str(policy_dataset), "--model", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["weights"] == "random weights" and data["data_kind"] == "synthetic"
    assert set(data["results"]["open"]) == {"model", "no_motion", "train_mean"}
    # the training summary table says it too
    train_cmd.print_summary(summary)
    text = capsys.readouterr().out
    assert "random weights, synthetic data" in text and "vjepa-tiny (random weights)" in text


def test_backbone_without_weights_is_refused(policy_dataset, tmp_path, capsys):
    code = main(["train", "--data", str(policy_dataset), "--action", "open", "--out", str(tmp_path / "l"), "--backbone", "vjepa-l"])
    err = capsys.readouterr().err
    assert code == 2
    assert "--checkpoint" in err and "--random-weights" in err and "Traceback" not in err
    code = main(["train", "--data", str(policy_dataset), "--action", "pour", "--out", str(tmp_path / "p"), "--backbone", "vjepa-tiny"])
    assert code == 2 and "no usable clip of action 'pour'" in capsys.readouterr().err


@pytest.mark.slow
def test_killed_training_resumes_where_it_stopped(trained, policy_dataset, tmp_path):
    ref_out, ref = trained
    out = tmp_path / "resume"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cli_args(policy_dataset, out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                            start_new_session=True)
    ck = out / "checkpoint.pt"
    deadline = time.time() + 400
    while not ck.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert ck.exists(), f"no checkpoint before the kill: {proc.stderr.read()[-2000:]}"
    stopped = torch.load(ck, weights_only=True)["epoch"]
    assert 1 <= stopped < EPOCHS, "the run finished before it was killed; the test needs a longer run"
    assert not (out / "model.pt").exists()

    again = subprocess.run(cli_args(policy_dataset, out) + ["--json"], capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    summary = json.loads(again.stdout[again.stdout.index("{"):])
    assert summary["resumed_after_epoch"] == stopped and summary["epochs"] == EPOCHS
    hist = json.loads((out / "history.json").read_text())
    ref_hist = json.loads((ref_out / "history.json").read_text())
    # the resumed run is the uninterrupted one: same steps, same losses, same weights
    assert len(hist["step_loss"]) == len(ref_hist["step_loss"])
    np.testing.assert_allclose(hist["step_loss"], ref_hist["step_loss"], rtol=1e-4, atol=1e-5)
    a = torch.load(out / "model.pt", weights_only=True)["model"]
    b = torch.load(ref_out / "model.pt", weights_only=True)["model"]
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-5, msg=k)
    # a finished run asked again trains nothing more
    assert train(policy_dataset, out)["steps"] == len(hist["step_loss"])


def test_other_settings_in_the_same_folder_are_refused(trained, policy_dataset, tmp_path):
    out, _ = trained
    with pytest.raises(TrainingError, match="other settings"):
        train(policy_dataset, out, epochs=EPOCHS + 1)
    with pytest.raises(TrainingError, match="holds a run for action 'open'"):
        train(policy_dataset, out, action="pour")


def _fake_vjepa_file(path: Path, seed: int) -> Path:
    """A V-JEPA file in the released layout (`module.backbone.` names) holding random tiny weights."""
    from embodiswap.models.policy.backbones import build_backbone

    torch.manual_seed(seed)
    bb = build_backbone("vjepa-tiny", allow_random=True)
    enc = {f"module.backbone.{k}": v for k, v in bb.encoder.state_dict().items()}
    pred = {f"module.backbone.{k}": v for k, v in bb.predictor.state_dict().items()}
    torch.save({"encoder": enc, "predictor": pred, "target_encoder": enc, "epoch": 1}, path)
    return path


def test_checkpoint_backbone_is_pretrained_and_must_match(policy_dataset, tmp_path, capsys):
    weights = _fake_vjepa_file(tmp_path / "vjepa-tiny.pth.tar", seed=7)
    out = tmp_path / "pre"
    summary = train(policy_dataset, out, epochs=1, checkpoint=str(weights))
    assert summary["pretrained"] is True and summary["honesty"] == "pretrained, synthetic data"
    saved = torch.load(out / "model.pt", weights_only=True)["model"]
    # the frozen encoder comes back from its own file: the model file holds the trained parts only
    assert saved and all(k.startswith(("probe.", "backbone.predictor.")) for k in saved)
    assert main(["evaluate", "--data", str(policy_dataset), "--model", str(out)]) == 0
    text = capsys.readouterr().out
    assert "backbone weights: pretrained" in text and "RANDOM" not in text
    _fake_vjepa_file(weights, seed=8)  # another encoder under the same name
    assert main(["evaluate", "--data", str(policy_dataset), "--model", str(out)]) == 2
    assert "frozen backbone differs" in capsys.readouterr().err


def test_progress_inputs_read_where_the_action_began_in_training_and_in_the_loop(trained, policy_dataset, tmp_path):
    from types import SimpleNamespace

    from embodiswap.models.policy.deploy import ModelPolicy

    out = tmp_path / "progress"
    train(policy_dataset, out, epochs=1, inputs="progress")
    config = json.loads((out / "config.json").read_text())
    assert config["spec"]["inputs"]["location"] == "start" and config["spec"]["inputs"]["proprio"] == "use"
    assert np.isfinite(evaluate_cmd.execute(str(policy_dataset), str(out))["results"]["open"]["model"]["translation_m"])

    rng = np.random.default_rng(0)
    obs = SimpleNamespace(rgb=rng.integers(0, 255, (72, 96, 3), dtype=np.uint8), K=np.array([[80.0, 0, 48], [0, 80, 36], [0, 0, 1]]),
                          T_camera_hand=np.eye(4), location_camera=np.zeros(3), start_camera=np.array([0.1, 0.0, 0.5]))
    moved = SimpleNamespace(**{**vars(obs), "start_camera": np.array([-0.1, 0.05, 0.4])})
    progress = ModelPolicy(load_trained(PolicyRunDir(out))[0])
    assert not np.allclose(progress.act(obs), progress.act(moved))  # the start point reaches the probe
    paper = ModelPolicy(load_trained(PolicyRunDir(trained[0]))[0])  # open, the paper's inputs: a placeholder location
    np.testing.assert_array_equal(paper.act(obs), paper.act(moved))
