"""The training loop of one policy, its checkpoint format and resume (no Prefect, no dataset reading).

`Trainer` runs the recipe of `policy.TrainSettings` over a torch Dataset of `data.PolicyFrames`
samples: AdamW (`policy.make_optimizer`), the cosine learning rate stepped once per batch, the
held-out L1 after every epoch, and a checkpoint after every epoch holding the learned weights,
the optimiser, the scheduler, the epoch, the RNG state and the loss history. Running it again on
the same folder resumes after the last finished epoch and ends with the weights an uninterrupted
run ends with. `save_model` then writes the final model file (the weights only).

Where the files go is the caller's: a `RunFiles` (`storage.policy_data.PolicyRunDir` is one), so
this module reads no dataset and knows no folder layout. A checkpoint carries a key of the run's
settings (`run_key`); one made with other settings is refused, never silently resumed.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from embodiswap.models.policy.policy import (
    Policy,
    TrainSettings,
    cosine_lr,
    load_policy_weights,
    make_optimizer,
    policy_weights,
    predict_loader,
    training_step,
)
from embodiswap.models.policy.mirror import flip_label
from embodiswap.models.policy.probe import scaled_l1, target_stats

CHECKPOINT_FORMAT = "embodiswap-policy-checkpoint/1"


class TrainingError(RuntimeError):
    """Training cannot start or go on; the message names the reason and the fix."""


class RunFiles(Protocol):
    """The files of one training run, as `storage.policy_data.PolicyRunDir` has them."""

    root: Path
    checkpoint: Path
    model: Path
    history: Path

    def save_torch(self, path: Path, data: dict) -> None: ...

    def load_torch(self, path: Path) -> dict: ...

    def write_json(self, path: Path, data: Any) -> None: ...


def run_key(data: dict) -> str:
    """16 hex digits of the SHA-256 of `data` as sorted JSON: what a resumed checkpoint must match."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def resolve_device(name: str) -> torch.device:
    """"auto" -> cuda when available, else cpu; anything else as torch names it."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise TrainingError(f"--device {name}: this torch sees no CUDA GPU; use --device cpu (or auto)")
    return device


def device_problem(name: str) -> str | None:
    """What is wrong with a device name (`resolve_device` would refuse it), or None: for checking
    an option before anything is written."""
    try:
        resolve_device(name)
    except TrainingError as exc:
        return str(exc)
    except RuntimeError:  # torch's own refusal of a name it does not know
        return f"--device {name}: not a device; use auto, cpu, cuda or cuda:N"
    return None


def to_device(batch: dict, device: torch.device) -> dict:
    """The batch's tensors on `device` (other values as they are)."""
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def frozen_fingerprint(policy: Policy, saved: dict[str, torch.Tensor]) -> list[float]:
    """[count, sum, sum of squares] of the parameters a weights file does not hold: loading it onto
    another backbone (another weights file) is caught by it."""
    vals = [p.detach().double() for n, p in policy.named_parameters() if n not in saved]
    if not vals:
        return [0.0, 0.0, 0.0]
    return [float(sum(v.numel() for v in vals)), float(sum(v.sum() for v in vals)), float(sum((v * v).sum() for v in vals))]


def load_learned(policy: Policy, state: dict[str, torch.Tensor], fingerprint: list[float], where: Path) -> None:
    """Load saved weights and check the frozen backbone is the one they were trained on."""
    try:
        load_policy_weights(policy, state)
    except ValueError as exc:
        raise TrainingError(f"{where}: {exc}") from None
    now = frozen_fingerprint(policy, state)
    if not np.allclose(now, fingerprint, rtol=1e-6, atol=1e-6):
        raise TrainingError(f"the frozen backbone differs from the one {where} was trained with (fingerprint {now} vs {fingerprint}); "
                            "pass the same --checkpoint file as in training")


def load_finished(policy: Policy, files: RunFiles) -> dict[str, Any]:
    """Load a run's final model, or its last checkpoint when training did not finish.

    Returns:
        {"loaded": "final model" or "last checkpoint (training did not finish)", "epoch": int}.
    """
    if files.model.is_file():
        path, what = files.model, "final model"
    elif files.checkpoint.is_file():
        path, what = files.checkpoint, "last checkpoint (training did not finish)"
    else:
        raise FileNotFoundError(f"{files.root} has neither model.pt nor checkpoint.pt; train first with embodiswap train --out {files.root}")
    data = files.load_torch(path)
    load_learned(policy, data["model"], data["frozen_fingerprint"], path)
    return {"loaded": what, "epoch": int(data["epoch"])}


def predict_all(policy: Policy, ds, batch_size: int, seed: int = 0,
                device: torch.device | str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Predictions and labels (N, 9) over a dataset, in eval mode (seeded: the noisy location draws)."""
    from torch.utils.data import DataLoader

    torch.manual_seed(seed)
    out = predict_loader(policy, DataLoader(ds, batch_size=batch_size, shuffle=False), device)
    return out["pred"], out["label"]


class Trainer:
    """Train one policy epoch by epoch, a checkpoint after each; resume from the last one.

    Attributes:
        steps_per_epoch: batches per epoch (the last one may be short).
        history: {"step_loss": [float per step], "epochs": [one dict per finished epoch:
            epoch, train_l1, held_out_l1 (None without held-out frames), lr, seconds],
            "steps_per_epoch": int}; saved in every checkpoint and as JSON.
        start_epoch: epochs already done (0, or the resumed checkpoint's epoch).
        samples: training samples seen by this process; train_seconds: its time in `fit`.
    """

    def __init__(self, policy: Policy, settings: TrainSettings, train_ds, held_ds, files: RunFiles, key: str,
                 device: torch.device | str = "cpu"):
        """
        Args:
            policy: the policy to train, already on `device`.
            settings: the recipe (epochs, batch size, learning rates, seed, gradient clip).
            train_ds: training samples (`data.PolicyFrames`: `set_epoch`, `__len__`, dict samples).
            held_ds: held-out samples (evaluated after every epoch, without augmentation).
            files: where the checkpoint, the model and the history go.
            key: `run_key` of the run's settings; a checkpoint with another key is refused.
            device: where training runs.
        """
        if len(train_ds) == 0:
            raise TrainingError("the training clips have no valid frame")
        self.policy, self.settings, self.files, self.key = policy, settings, files, key
        self.train_ds, self.held_ds = train_ds, held_ds
        if settings.label_norm == "standardise":  # (a resumed run's checkpoint restores the same stats)
            labels = train_ds.labels()
            if train_ds.train and train_ds.settings.flip_prob > 0:  # flipped samples show mirrored labels
                labels = np.concatenate([labels, flip_label(labels)])
            policy.probe.set_target_stats(*target_stats(labels))
        self.device = torch.device(device)
        self.steps_per_epoch = math.ceil(len(train_ds) / settings.batch_size)
        total_steps = self.steps_per_epoch * settings.epochs
        self.optimizer = make_optimizer(policy, settings)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, lambda s: cosine_lr(s, total_steps, settings) / settings.lr)
        self.history: dict[str, Any] = {"step_loss": [], "epochs": [], "steps_per_epoch": self.steps_per_epoch}
        self.start_epoch = 0
        self.samples = 0
        self.train_seconds = 0.0

    def discard(self) -> None:
        """Delete the run's checkpoint, model and history (start again)."""
        for p in (self.files.checkpoint, self.files.model, self.files.history):
            p.unlink(missing_ok=True)

    def resume(self, describe_mismatch: Callable[[], str] | None = None) -> int | None:
        """Restore the last checkpoint, if there is one; returns its epoch (None: starting afresh).

        Args:
            describe_mismatch: what differs from the checkpoint's run, for the refusal's message.
        """
        path = self.files.checkpoint
        if not path.is_file():
            return None
        ck = self.files.load_torch(path)
        if ck.get("format") != CHECKPOINT_FORMAT or ck.get("config_key") != self.key:
            detail = (describe_mismatch() if describe_mismatch else "") or "its split or version"
            raise TrainingError(f"{self.files.root} holds a training run with other settings ({detail}); "
                                "use another --out folder, the same options, or --restart to start over")
        load_learned(self.policy, ck["model"], ck["frozen_fingerprint"], path)
        self.optimizer.load_state_dict(ck["optimizer"])
        self.scheduler.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["rng"]["torch"])
        if self.device.type == "cuda" and "cuda" in ck["rng"]:
            torch.cuda.set_rng_state(ck["rng"]["cuda"], self.device)
        self.history = ck["history"]
        self.start_epoch = int(ck["epoch"])
        return self.start_epoch

    def fit(self, on_step: Callable[[int, float], None] | None = None,
            on_epoch: Callable[[dict], None] | None = None) -> dict[str, Any]:
        """Train the remaining epochs; returns the history.

        Args:
            on_step: called with (global step index, L1 loss) after every optimisation step.
            on_epoch: called with the epoch's history entry once its checkpoint is written.
        """
        from torch.utils.data import DataLoader

        s, policy, device = self.settings, self.policy, self.device
        t_train = time.perf_counter()
        for epoch in range(self.start_epoch, s.epochs):
            t0 = time.perf_counter()
            self.train_ds.set_epoch(epoch)
            order = torch.randperm(len(self.train_ds), generator=torch.Generator().manual_seed(s.seed * 100_003 + epoch))
            losses = []
            lr_epoch = self.optimizer.param_groups[0]["lr"]
            for batch in DataLoader(self.train_ds, batch_size=s.batch_size, sampler=order.tolist()):
                loss = training_step(policy, self.optimizer, to_device(batch, device), lr=None, grad_clip=s.grad_clip)
                self.scheduler.step()
                step = len(self.history["step_loss"])
                self.history["step_loss"].append(loss)
                losses.append(loss)
                self.samples += len(batch["label"])
                if on_step:
                    on_step(step, loss)
            held_l1 = None
            if len(self.held_ds):
                pred, target = predict_all(policy, self.held_ds, s.batch_size, seed=s.seed, device=device)
                held_l1 = float(scaled_l1(torch.from_numpy(pred), torch.from_numpy(target), policy.probe.target_scale))
            entry = {"epoch": epoch + 1, "train_l1": float(np.mean(losses)), "held_out_l1": held_l1, "lr": lr_epoch,
                     "seconds": round(time.perf_counter() - t0, 3)}
            self.history["epochs"].append(entry)
            self.save_checkpoint(epoch + 1)
            self.files.write_json(self.files.history, self.history)
            if on_epoch:
                on_epoch(entry)
        self.train_seconds += time.perf_counter() - t_train
        return self.history

    def save_checkpoint(self, epoch: int) -> None:
        """Write the checkpoint after `epoch` finished epochs (atomically, by `files.save_torch`)."""
        weights = policy_weights(self.policy)
        cuda = self.device.type == "cuda"
        self.files.save_torch(self.files.checkpoint, {
            "format": CHECKPOINT_FORMAT, "config_key": self.key, "epoch": epoch, "step": len(self.history["step_loss"]),
            "model": weights, "frozen_fingerprint": frozen_fingerprint(self.policy, weights),
            "optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict(),
            "rng": {"torch": torch.get_rng_state(), **({"cuda": torch.cuda.get_rng_state(self.device)} if cuda else {})},
            "history": self.history,
        })

    def save_model(self) -> None:
        """Write the final model file from the last checkpoint: its epoch, weights and fingerprint."""
        ck = self.files.load_torch(self.files.checkpoint)
        self.files.save_torch(self.files.model, {"format": CHECKPOINT_FORMAT, "epoch": ck["epoch"], "model": ck["model"],
                                                 "frozen_fingerprint": ck["frozen_fingerprint"]})
