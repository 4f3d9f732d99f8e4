"""The training loop, the checkpoint and resume of models.policy.trainer, without Prefect or a dataset.

The run's files go to a folder through a minimal `RunFiles` written here (not the storage
layer's), the samples come from `PolicyFrames` over clips made in memory.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from embodiswap.models.policy.augment import AugmentSettings
from embodiswap.models.policy.data import PolicyFrames
from embodiswap.models.policy.policy import PolicySpec, TrainSettings
from embodiswap.models.policy.probe import ProbeSettings, action_inputs
from embodiswap.models.policy.trainer import (
    CHECKPOINT_FORMAT,
    Trainer,
    TrainingError,
    load_finished,
    run_key,
)

SPEC = PolicySpec(backbone="vjepa-tiny", action="open", inputs=action_inputs("open"),
                  probe=ProbeSettings(dim=32, num_heads=4, num_queries=2), seed=0)
SETTINGS = TrainSettings(epochs=3, batch_size=4, lr=1e-3, seed=0)


class Files:
    """The four files a Trainer writes, in one folder."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.checkpoint, self.model, self.history = (self.root / n for n in ("checkpoint.pt", "model.pt", "history.json"))

    def save_torch(self, path: Path, data: dict) -> None:
        torch.save(data, path)

    def load_torch(self, path: Path) -> dict:
        return torch.load(path, weights_only=True)

    def write_json(self, path: Path, data) -> None:
        path.write_text(json.dumps(data))


def _clip(clip_id: str, n: int, seed: int) -> SimpleNamespace:
    """A labelled clip in memory, with what `PolicyFrames` reads (`data.LabelledClipLike`)."""
    rng = np.random.default_rng(seed)
    proprio = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
    proprio[:, :3, 3] = rng.normal(scale=0.1, size=(n, 3))
    K = np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])
    frames = rng.integers(0, 255, size=(n, 48, 64, 3), dtype=np.uint8)
    label = np.tile(np.array([0.01, 0.0, 0.02, 1, 0, 0, 0, 1, 0], np.float32), (n, 1)) + rng.normal(scale=0.01, size=(n, 9)).astype(np.float32)
    return SimpleNamespace(clip_id=clip_id, K=K, frames=frames, index=np.arange(n), label=label, proprio=proprio,
                           location=rng.normal(size=(n, 3)).astype(np.float32))


def _trainer(root: Path, settings: TrainSettings = SETTINGS, key: str = "k1", spec: PolicySpec = SPEC) -> Trainer:
    policy = spec.build(allow_random=True)
    size = policy.backbone.info.img_size
    train = PolicyFrames([_clip("a", 6, 0), _clip("b", 4, 1)], AugmentSettings(out_size=size), train=True, seed=settings.seed)
    held = PolicyFrames([_clip("c", 3, 2)], AugmentSettings(out_size=size), train=False, seed=settings.seed)
    return Trainer(policy, settings, train, held, Files(root), key)


class Stop(Exception):
    pass


def test_fit_writes_a_checkpoint_each_epoch_and_the_model(tmp_path):
    torch.set_num_threads(1)
    t = _trainer(tmp_path)
    steps, epochs = [], []
    history = t.fit(on_step=lambda i, loss: steps.append(i), on_epoch=lambda e: epochs.append((e["epoch"], t.files.checkpoint.is_file())))
    assert t.steps_per_epoch == 3 and steps == list(range(9)) and len(history["step_loss"]) == 9
    assert epochs == [(1, True), (2, True), (3, True)]  # the checkpoint is written before on_epoch
    assert all(e["held_out_l1"] is not None for e in history["epochs"]) and t.samples == 30
    ck = torch.load(t.files.checkpoint, weights_only=True)
    assert ck["format"] == CHECKPOINT_FORMAT and ck["config_key"] == "k1" and ck["epoch"] == 3 and ck["step"] == 9
    assert ck["scheduler"]["last_epoch"] == 9
    assert ck["optimizer"]["param_groups"][0]["lr"] == pytest.approx(SETTINGS.final_lr, rel=1e-3)  # the cosine's end
    assert json.loads(t.files.history.read_text())["step_loss"] == history["step_loss"]
    t.save_model()
    model = torch.load(t.files.model, weights_only=True)
    assert set(model) == {"format", "epoch", "model", "frozen_fingerprint"} and model["epoch"] == 3
    # the model file loads back into a fresh policy and predicts what the trained one predicts
    fresh = SPEC.build(allow_random=True)
    assert load_finished(fresh, t.files) == {"loaded": "final model", "epoch": 3}
    batch = next(iter(torch.utils.data.DataLoader(t.held_ds, batch_size=3)))
    t.policy.eval(), fresh.eval()
    with torch.no_grad():
        torch.testing.assert_close(fresh(batch["frames"], batch["proprio"], batch["location"]),
                                   t.policy(batch["frames"], batch["proprio"], batch["location"]))


def test_an_interrupted_run_resumes_to_the_uninterrupted_result(tmp_path):
    torch.set_num_threads(1)
    ref = _trainer(tmp_path / "ref")
    ref.fit()
    stopped = _trainer(tmp_path / "run")
    assert stopped.resume() is None

    def stop_after_first(entry):
        if entry["epoch"] == 1:
            raise Stop

    with pytest.raises(Stop):
        stopped.fit(on_epoch=stop_after_first)
    again = _trainer(tmp_path / "run")  # a new process: a fresh policy, optimiser and RNG
    torch.manual_seed(123)
    assert again.resume() == 1 and again.start_epoch == 1 and len(again.history["step_loss"]) == 3
    again.fit()
    np.testing.assert_allclose(again.history["step_loss"], ref.history["step_loss"], rtol=1e-5, atol=1e-6)
    a, b = again.policy.state_dict(), ref.policy.state_dict()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6, msg=k)
    # a finished run resumed trains nothing more
    done = _trainer(tmp_path / "run")
    assert done.resume() == 3 and done.fit()["step_loss"] == again.history["step_loss"]


def test_a_checkpoint_of_other_settings_is_refused_and_discard_starts_again(tmp_path):
    torch.set_num_threads(1)
    t = _trainer(tmp_path, settings=SETTINGS.model_copy(update={"epochs": 1}))
    t.fit()
    with pytest.raises(TrainingError, match=r"other settings \(epochs: 1 -> 2\); use another --out folder"):
        _trainer(tmp_path, key="k2").resume(lambda: "epochs: 1 -> 2")
    with pytest.raises(TrainingError, match=r"other settings \(its split or version\)"):
        _trainer(tmp_path, key="k2").resume()
    t.discard()
    assert not t.files.checkpoint.exists() and _trainer(tmp_path).resume() is None
    with pytest.raises(FileNotFoundError, match="neither model.pt nor checkpoint.pt"):
        load_finished(SPEC.build(allow_random=True), t.files)


def test_run_key_is_order_free_and_setting_sensitive():
    assert run_key({"a": 1, "b": [1, 2]}) == run_key({"b": [1, 2], "a": 1})
    assert run_key({"a": 1}) != run_key({"a": 2}) and len(run_key({})) == 16
