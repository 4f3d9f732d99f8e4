"""The policy flows: train, evaluate, and the frozen-backbone comparison (Prefect).

- `train_flow`: split the clips of one action by clip (seeded, recorded in `split.json`), train
  with the paper's recipe (`models.policy.policy.TrainSettings`), a checkpoint after every epoch
  (model, optimiser, scheduler, epoch, RNG state), resumed by running the same command again;
  the loss curve as a PNG and in a Rerun recording.
- `evaluate_flow`: the held-out clips' errors beside the no-motion and training-mean baselines on
  the same frames, as a Table I style markdown table.
- `compare_flow`: one probe per backbone and action (frozen backbone, no proprioception or
  location), a row per backbone; a backbone that cannot run here is a row with the reason.

Every table says whether the backbone weights were pretrained or random and whether the data is
synthetic. The model folder's files are described in `storage.policy_data`.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from prefect import flow, task
from prefect.cache_policies import NO_CACHE
from pydantic import BaseModel, ConfigDict

from embodiswap.models.policy.augment import AugmentSettings
from embodiswap.models.policy.backbones import BACKBONES, TABLE_I
from embodiswap.models.policy.data import PolicyFrames, split_by_clip
from embodiswap.models.policy.metrics import errors_with_baselines, table_markdown
from embodiswap.models.policy.policy import (
    Policy,
    PolicySpec,
    TrainSettings,
    cosine_lr,
    load_policy_weights,
    make_optimizer,
    policy_weights,
    predict_loader,
    training_step,
)
from embodiswap.models.policy.probe import NO_EXTRA_INPUTS, ActionInputs, ProbeSettings, action_inputs, l1_loss
from embodiswap.models.registry import UnknownBackendError
from embodiswap.models.weights import MissingWeightsError
from embodiswap.storage.policy_data import LabelledClip, PolicyRunDir, open_dataset, read_labelled_clip, usable_clips

# Our CPU size has no released weights to load: it runs with random weights without being asked
# (and says so). Every other backbone needs --checkpoint FILE or --random-weights.
RANDOM_BY_DEFAULT = ("vjepa-tiny", "vjepa-tiny+T")
CHECKPOINT_FORMAT = "embodiswap-policy-checkpoint/1"


class TrainRequest(BaseModel):
    """What `embodiswap train` is asked for, beside the recipe (`TrainSettings`)."""

    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True, frozen=True)

    data: str
    """Path of the Zarr dataset made by `embodiswap run`."""
    action: str
    """The action to train on (open, close, pour, cut, place): the paper trains one policy per action."""
    out: str
    """Model folder: checkpoints, split, losses, plots; running the same command again resumes there."""
    backbone: str = "vjepa-l"
    """Backbone name (vjepa-tiny, vjepa-l, vjepa-h, vjepa-l+T, resnet50, dinov2, r3m, ...)."""
    checkpoint: str | None = None
    """Local weights of the backbone (the official V-JEPA file, e.g. vitl16.pth.tar; features dir for octo/pi0/roboflamingo)."""
    random_weights: bool = False
    """Allow a backbone without --checkpoint to run with random weights (vjepa-tiny always may); every report says so."""
    encoder_key: Literal["encoder", "target_encoder"] = "encoder"
    """V-JEPA: which encoder of the checkpoint file (the context encoder the predictor was trained with, by default)."""
    inputs: Literal["paper", "none"] = "paper"
    """Extra probe inputs: the paper's per-action proprioception/location table, or none (placeholders, as in the backbone comparison)."""
    probe_dim: int = 384
    """Width of the attention probe."""
    held_out: float = 0.2
    """Fraction of each action's clips held out for evaluation (at least one clip)."""
    split_seed: int = 0
    """Seed of the held-out split by clip."""
    threads: int = 0
    """torch CPU threads (0: torch's default)."""
    device: str = "auto"
    """Where to train: auto (cuda when there is one, else cpu), cpu, cuda, cuda:1, ..."""
    restart: bool = False
    """Discard the model folder's checkpoint and start again instead of resuming."""
    images: Literal["composite", "source"] = "composite"
    """Learn from the robot composites, or from the raw human frames (source/rgb: the zero-shot ablation)."""


class TrainingError(RuntimeError):
    """Training cannot start or go on; the message names the reason and the fix."""


def random_allowed(req: TrainRequest) -> bool:
    """Whether the backbone may be built with random weights."""
    return req.random_weights or req.backbone in RANDOM_BY_DEFAULT


def probe_inputs(req: TrainRequest) -> ActionInputs:
    """The probe's extra inputs for the request."""
    return NO_EXTRA_INPUTS if req.inputs == "none" else action_inputs(req.action)


def resolve_device(name: str) -> torch.device:
    """"auto" -> cuda when available, else cpu; anything else as torch names it."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise TrainingError(f"--device {name}: this torch sees no CUDA GPU; use --device cpu (or auto)")
    return device


def _to(batch: dict, device: torch.device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def _console():
    from rich.console import Console

    return Console(width=None if sys.stdout.isatty() else 130, highlight=False)


def _key(data: dict) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- the split by clip


def split_clips(clip_ids: list[str], fraction: float, seed: int, action: str) -> dict[str, list[str]]:
    """Held-out clips of one action (`data.split_by_clip`: seeded, whole clips, at least one)."""
    train, held = split_by_clip(clip_ids, fraction, seed)
    if not held:
        raise TrainingError(
            f"action {action!r} has {len(train)} usable clip(s); a held-out split by clip needs at least 2. "
            f"Make more clips, e.g. embodiswap run --out DATA --actions {action} --clips 3"
        )
    return {"train": train, "held_out": held}


@task(name="split-by-clip", cache_policy=NO_CACHE, persist_result=False)
def split_task(req: TrainRequest) -> dict[str, Any]:
    """The split of the run: read from `split.json` when the folder has one, else made and written."""
    run = PolicyRunDir(req.out)
    ds = open_dataset(req.data)
    listing = usable_clips(ds, [req.action])
    if run.split.is_file() and not req.restart:
        split = run.read_json(run.split)
        if split.get("action") != req.action:
            raise TrainingError(f"{run.root} holds a run for action {split.get('action')!r}, not {req.action!r}; "
                                "use another --out folder (one model per action), or --restart to start over")
        known = set(listing.by_action.get(req.action, []))
        gone = [c for c in split["train"] + split["held_out"] if c not in known]
        if gone:
            raise TrainingError(f"{run.split} names clips the dataset {req.data} no longer has usable: {', '.join(gone)}; "
                                "train into a new --out folder (or pass --restart)")
        return split
    ids = listing.by_action.get(req.action, [])
    if not ids:
        skipped = "; ".join(f"{c}: {r}" for c, r in listing.skipped.items()) or "no clips of that action"
        raise TrainingError(f"dataset {req.data} has no usable clip of action {req.action!r} ({skipped}); "
                            f"actions with labelled clips: {', '.join(sorted(usable_clips(ds).by_action)) or 'none'}")
    split = {"action": req.action, "seed": req.split_seed, "fraction": req.held_out,
             **split_clips(ids, req.held_out, req.split_seed, req.action),
             "skipped": listing.skipped, "sources": {c: listing.sources[c] for c in ids}}
    run.create()
    run.write_json(run.split, split)
    return split


# --------------------------------------------------------------------------- building and saving a policy


def policy_spec(config: dict) -> PolicySpec:
    """The `PolicySpec` a run's `config.json` records."""
    return PolicySpec.model_validate(config["spec"])


def build_from_config(config: dict) -> Policy:
    """Build the policy a `config.json` describes (random parts seeded as in training)."""
    req = TrainRequest.model_validate(config["request"])
    return policy_spec(config).build(weights=req.checkpoint, allow_random=random_allowed(req))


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


def load_trained(run: PolicyRunDir) -> tuple[Policy, dict, dict]:
    """The trained policy of a model folder, its config, and what was loaded (final or last checkpoint)."""
    config = run.read_json(run.config)
    policy = build_from_config(config)
    if run.model.is_file():
        data, what = run.load_torch(run.model), "final model"
    elif run.checkpoint.is_file():
        data, what = run.load_torch(run.checkpoint), "last checkpoint (training did not finish)"
    else:
        raise FileNotFoundError(f"{run.root} has neither model.pt nor checkpoint.pt; train first with embodiswap train --out {run.root}")
    load_learned(policy, data["model"], data["frozen_fingerprint"], run.model if what == "final model" else run.checkpoint)
    return policy, config, {"loaded": what, "epoch": int(data["epoch"])}


# --------------------------------------------------------------------------- training


def read_clips(data: str, ids: list[str], frames: bool = True, images: str = "composite") -> list[LabelledClip]:
    """Read the given clips of a dataset (`images`: "composite" frames, or the raw "source" ones)."""
    ds = open_dataset(data)
    return [read_labelled_clip(ds, c, frames=frames, images=images) for c in ids]


def make_frames(policy: Policy, clips: list[LabelledClip], train: bool, seed: int) -> PolicyFrames:
    """The torch Dataset for a policy's backbone (its input size and kind)."""
    info = policy.backbone.info
    bank = policy.backbone.bank if info.input == "features" else None
    return PolicyFrames(clips, AugmentSettings(out_size=info.img_size or 224), train=train, seed=seed,
                        clip_frames=info.clip_frames, features=bank)


def predict_all(policy: Policy, ds: PolicyFrames, batch_size: int, seed: int = 0,
                device: torch.device | str = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Predictions and labels (N, 9) over a dataset, in eval mode (seeded: the noisy location draws)."""
    from torch.utils.data import DataLoader

    torch.manual_seed(seed)
    out = predict_loader(policy, DataLoader(ds, batch_size=batch_size, shuffle=False), device)
    return out["pred"], out["label"]


class _Bars:
    """Epoch and step progress bars (drawn only on a terminal)."""

    def __init__(self, epochs: int, start: int, steps: int):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.p = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                          TimeRemainingColumn(), TextColumn("{task.fields[note]}"), disable=not sys.stderr.isatty())
        self.p.start()
        self.epochs = self.p.add_task("epochs", total=epochs, completed=start, note="")
        self.steps = self.p.add_task("steps", total=steps, note="")

    def step(self, loss: float) -> None:
        self.p.update(self.steps, advance=1, note=f"L1 {loss:.4f}")

    def epoch(self, note: str) -> None:
        self.p.update(self.epochs, advance=1, note=note)
        self.p.reset(self.steps)

    def close(self) -> None:
        self.p.stop()


def _recording(run: PolicyRunDir, history: dict):
    """A Rerun recording of the losses, rewritten whole (the history so far, then live)."""
    import rerun as rr

    rec = rr.RecordingStream("embodiswap-train", recording_id=run.root.name)
    rec.save(run.recording)
    for step, loss in enumerate(history["step_loss"]):
        rec.set_time("step", sequence=step)
        rec.log("loss/train_step", rr.Scalars(loss))
    for e in history["epochs"]:
        _log_epoch(rec, e)
    return rec


def _log_epoch(rec, e: dict) -> None:
    import rerun as rr

    rec.set_time("epoch", sequence=e["epoch"])
    rec.log("loss/train_epoch", rr.Scalars(e["train_l1"]))
    if e.get("held_out_l1") is not None:
        rec.log("loss/held_out", rr.Scalars(e["held_out_l1"]))
    rec.log("lr", rr.Scalars(e["lr"]))


def plot_losses(history: dict, path: Path, title: str) -> Path:
    """The loss curve as a PNG: per-step training L1, per-epoch training and held-out L1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    steps = history["step_loss"]
    spe = max(1, history.get("steps_per_epoch", 1))
    if steps:
        ax.plot(np.arange(1, len(steps) + 1) / spe, steps, color="0.7", lw=0.8, label="train L1 (step)")
    ep = history["epochs"]
    if ep:
        x = [e["epoch"] for e in ep]
        ax.plot(x, [e["train_l1"] for e in ep], "o-", color="C0", label="train L1 (epoch mean)")
        held = [e.get("held_out_l1") for e in ep]
        if any(h is not None for h in held):
            ax.plot(x, held, "s-", color="C1", label="held-out L1 (no augmentation)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("L1 loss over the 9 numbers")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def honesty(pretrained: bool, synthetic: bool, sources: dict[str, str] | None = None) -> str:
    """The words every report carries: weights and data."""
    data = "synthetic data" if synthetic else "real data"
    if sources:
        n_syn = sum(s == "synthetic" for s in sources.values())
        if 0 < n_syn < len(sources):
            data = f"mixed data ({n_syn} of {len(sources)} clips synthetic)"
    return f"{'pretrained' if pretrained else 'random weights'}, {data}"


def fit(req: TrainRequest, settings: TrainSettings, split: dict, quiet: bool = False,
        on_epoch: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Train (or resume) into the model folder; returns the run's summary.

    Args:
        req: the request.
        settings: the recipe.
        split: from `split_task`.
        quiet: no per-epoch lines (the comparison prints its own table).
        on_epoch: called with the number of finished epochs after each checkpoint is written.
    """
    t_start = time.perf_counter()
    if req.threads > 0:
        torch.set_num_threads(req.threads)
    run = PolicyRunDir(req.out)
    run.create()
    console = _console()
    if req.backbone not in BACKBONES:
        raise UnknownBackendError(f"unknown backbone {req.backbone!r}; known: {', '.join(sorted(BACKBONES))}")
    probe = ProbeSettings(dim=req.probe_dim, num_heads=8 if req.probe_dim % 8 == 0 else 4)
    spec = PolicySpec(backbone=req.backbone, action=req.action, inputs=probe_inputs(req), probe=probe, train=settings.train,
                      backbone_settings={"encoder_key": req.encoder_key} if req.backbone.startswith("vjepa") else {},
                      seed=settings.seed)
    config = {"format": "embodiswap-policy-run/1", "request": req.model_dump(), "settings": settings.model_dump(),
              "spec": spec.model_dump(mode="json")}
    # What must match for a checkpoint to be resumed: everything but bookkeeping options.
    same = {k: v for k, v in req.model_dump().items() if k not in ("restart", "threads", "device", "data", "out")}
    config_key = _key({"request": same, "settings": settings.model_dump(), "spec": config["spec"], "split": split["held_out"]})
    config["key"] = config_key
    device = resolve_device(req.device)
    policy = build_from_config(config).to(device)
    info = policy.describe()
    synthetic = all(s == "synthetic" for s in split["sources"].values())
    config.update(policy=info, synthetic=synthetic, honesty=honesty(info["pretrained"], synthetic, split["sources"]))

    train_clips = read_clips(req.data, split["train"], images=req.images)
    held_clips = read_clips(req.data, split["held_out"], images=req.images)
    train_ds = make_frames(policy, train_clips, train=True, seed=settings.seed)
    held_ds = make_frames(policy, held_clips, train=False, seed=settings.seed)
    if len(train_ds) == 0:
        raise TrainingError(f"the training clips {split['train']} have no valid frame")
    steps_per_epoch = math.ceil(len(train_ds) / settings.batch_size)
    total_steps = steps_per_epoch * settings.epochs
    optimizer = make_optimizer(policy, settings)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: cosine_lr(s, total_steps, settings) / settings.lr)
    history: dict[str, Any] = {"step_loss": [], "epochs": [], "steps_per_epoch": steps_per_epoch}
    start_epoch, resumed = 0, None

    if req.restart:
        for p in (run.checkpoint, run.model, run.history, run.summary):
            p.unlink(missing_ok=True)
    elif run.checkpoint.is_file():
        ck = run.load_torch(run.checkpoint)
        if ck.get("format") != CHECKPOINT_FORMAT or ck.get("config_key") != config_key:
            old = run.read_json(run.config) if run.config.is_file() else {}
            diff = {k: (old.get("request", {}).get(k), v) for k, v in same.items() if old.get("request", {}).get(k) != v}
            diff.update({k: (old.get("settings", {}).get(k), v) for k, v in settings.model_dump().items()
                         if old.get("settings", {}).get(k) != v})
            raise TrainingError(f"{run.root} holds a training run with other settings ({diff or 'its split or version'}); "
                                "use another --out folder, the same options, or --restart to start over")
        load_learned(policy, ck["model"], ck["frozen_fingerprint"], run.checkpoint)
        optimizer.load_state_dict(ck["optimizer"])
        scheduler.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["rng"]["torch"])
        if device.type == "cuda" and "cuda" in ck["rng"]:
            torch.cuda.set_rng_state(ck["rng"]["cuda"], device)
        history = ck["history"]
        start_epoch = resumed = int(ck["epoch"])
    run.write_json(run.config, config)

    label = f"{req.backbone} ({config['honesty']}), action {req.action}, train {settings.train}"
    if not quiet:
        console.print(f"[bold]train[/] {label}: {len(train_clips)} clips / {len(train_ds)} frames, held out "
                      f"{len(held_clips)} clips / {len(held_ds)} frames; {settings.epochs} epochs x {steps_per_epoch} steps, "
                      f"batch {settings.batch_size}" + (f"; resuming after epoch {resumed}" if resumed else ""))
    rec = _recording(run, history)
    bars = _Bars(settings.epochs, start_epoch, steps_per_epoch)
    from torch.utils.data import DataLoader

    samples = 0
    t_train = time.perf_counter()
    try:
        for epoch in range(start_epoch, settings.epochs):
            t0 = time.perf_counter()
            train_ds.set_epoch(epoch)
            order = torch.randperm(len(train_ds), generator=torch.Generator().manual_seed(settings.seed * 100_003 + epoch))
            losses = []
            lr_epoch = optimizer.param_groups[0]["lr"]
            for batch in DataLoader(train_ds, batch_size=settings.batch_size, sampler=order.tolist()):
                loss = training_step(policy, optimizer, _to(batch, device), lr=None, grad_clip=settings.grad_clip)
                scheduler.step()
                step = len(history["step_loss"])
                history["step_loss"].append(loss)
                rec.set_time("step", sequence=step)
                rec.log("loss/train_step", _scalar(loss))
                losses.append(loss)
                samples += len(batch["label"])
                bars.step(loss)
            held_l1 = None
            if len(held_ds):
                pred, target = predict_all(policy, held_ds, settings.batch_size, seed=settings.seed, device=device)
                held_l1 = float(l1_loss(torch.from_numpy(pred), torch.from_numpy(target)))
            entry = {"epoch": epoch + 1, "train_l1": float(np.mean(losses)), "held_out_l1": held_l1, "lr": lr_epoch,
                     "seconds": round(time.perf_counter() - t0, 3)}
            history["epochs"].append(entry)
            _log_epoch(rec, entry)
            weights = policy_weights(policy)
            run.save_torch(run.checkpoint, {
                "format": CHECKPOINT_FORMAT, "config_key": config_key, "epoch": epoch + 1, "step": len(history["step_loss"]),
                "model": weights, "frozen_fingerprint": frozen_fingerprint(policy, weights),
                "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                "rng": {"torch": torch.get_rng_state(), **({"cuda": torch.cuda.get_rng_state(device)} if device.type == "cuda" else {})},
                "history": history,
            })
            run.write_json(run.history, history)
            plot_losses(history, run.loss_png, label)
            note = f"train L1 {entry['train_l1']:.4f}" + (f", held-out L1 {held_l1:.4f}" if held_l1 is not None else "")
            bars.epoch(note)
            if not quiet:
                console.print(f"  epoch {epoch + 1}/{settings.epochs}: {note}, lr {lr_epoch:.2e}, {entry['seconds']:.1f} s")
            if on_epoch:
                on_epoch(epoch + 1)
    finally:
        bars.close()
        rec.flush()
    train_s = time.perf_counter() - t_train
    ck = run.load_torch(run.checkpoint)
    run.save_torch(run.model, {"format": CHECKPOINT_FORMAT, "epoch": ck["epoch"], "model": ck["model"],
                               "frozen_fingerprint": ck["frozen_fingerprint"]})
    plot_losses(history, run.loss_png, label)
    ep = history["epochs"]
    summary = {
        "model_dir": str(run.root), "backbone": req.backbone, "action": req.action, "train": settings.train,
        "pretrained": info["pretrained"], "synthetic": synthetic, "honesty": config["honesty"],
        "epochs": len(ep), "steps": len(history["step_loss"]), "resumed_after_epoch": resumed,
        "train_clips": len(train_clips), "held_out_clips": len(held_clips), "train_frames": len(train_ds), "held_out_frames": len(held_ds),
        "first_train_l1": ep[0]["train_l1"] if ep else None, "final_train_l1": ep[-1]["train_l1"] if ep else None,
        "final_held_out_l1": ep[-1]["held_out_l1"] if ep else None,
        "samples_per_s": round(samples / train_s, 2) if samples else None, "seconds": round(time.perf_counter() - t_start, 2),
        "trainable_parameters": info["trainable_parameters"], "parameters": info["parameters"],
        "files": {"loss_png": str(run.loss_png), "recording": str(run.recording), "checkpoint": str(run.checkpoint), "model": str(run.model)},
    }
    run.write_json(run.summary, summary)
    return summary


def _scalar(value: float):
    import rerun as rr

    return rr.Scalars(value)


@task(name="train-policy", cache_policy=NO_CACHE, persist_result=False)
def fit_task(req: TrainRequest, settings: TrainSettings, split: dict) -> dict[str, Any]:
    """Prefect task around `fit`."""
    return fit(req, settings, split)


@flow(name="embodiswap-train", log_prints=False)
def train_flow(request: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
    """Train a policy on one action of a dataset (resumes from the folder's last checkpoint).

    Args:
        request: a `TrainRequest` as a dict.
        settings: a `TrainSettings` as a dict (the paper's recipe by default).
    """
    req = TrainRequest.model_validate(request)
    s = TrainSettings.model_validate(settings)
    split = split_task(req)
    return fit_task(req, s, split)


# --------------------------------------------------------------------------- evaluation


def evaluate_run(data: str, model_dir: str, batch_size: int = 32, device: str = "auto") -> dict[str, Any]:
    """Errors of a trained policy on its held-out clips, beside both baselines on the same frames."""
    run = PolicyRunDir(model_dir)
    policy, config, loaded = load_trained(run)
    dev = resolve_device(device)
    policy.to(dev)
    split = run.read_json(run.split)
    req = TrainRequest.model_validate(config["request"])
    listing = usable_clips(open_dataset(data), [req.action])
    have = set(listing.by_action.get(req.action, []))
    gone = [c for c in split["held_out"] + split["train"] if c not in have]
    if gone:
        raise TrainingError(f"dataset {data} lacks usable clips the model's split names ({', '.join(gone)}); "
                            f"evaluate on the dataset it was trained on ({req.data})")
    held = read_clips(data, split["held_out"], images=config["request"].get("images", "composite"))
    train_labels = np.concatenate([c.label for c in read_clips(data, split["train"], frames=False)])
    ds = make_frames(policy, held, train=False, seed=int(config["settings"]["seed"]))
    if len(ds) == 0:
        raise TrainingError(f"the held-out clips {split['held_out']} have no valid frame to evaluate")
    pred, target = predict_all(policy, ds, batch_size, seed=int(config["settings"]["seed"]), device=dev)
    results = {req.action: errors_with_baselines(pred, target, train_labels)}
    info = config["policy"]
    synthetic = bool(config["synthetic"])
    words = honesty(info["pretrained"], synthetic, split.get("sources"))
    table = table_markdown(results, req.backbone, info["pretrained"], synthetic)
    md = "\n".join([
        f"# Evaluation: {req.backbone}, action {req.action} ({words})",
        "",
        table,
        "",
        f"Held-out clips (split by clip, never by frame): {', '.join(split['held_out'])}; {len(ds)} frames. "
        f"Training clips: {len(split['train'])}, {len(train_labels)} frames (the train-mean baseline's labels).",
        f"Rotation: '6D L1' is the mean absolute error over the 6 rotation numbers (unitless, the paper's likely metric); "
        f"'deg' is the mean geodesic angle. Model: {loaded['loaded']}, epoch {loaded['epoch']}, train {info['train']}, "
        f"proprio {info['proprio']}, location {info['location']}; backbone weights: "
        f"{'pretrained (' + str(info['weights']) + ')' if info['pretrained'] else 'random weights'}; data: "
        f"{'synthetic' if synthetic else 'real'}.",
    ])
    out = {
        "model_dir": str(run.root), "data": str(data), "backbone": req.backbone, "pretrained": info["pretrained"],
        "synthetic": synthetic, "honesty": words, "weights": "pretrained" if info["pretrained"] else "random weights",
        "data_kind": "synthetic" if synthetic else "real", "epoch": loaded["epoch"], "loaded": loaded["loaded"],
        "held_out_clips": split["held_out"], "frames": len(ds),
        "results": {a: {k: e.as_dict() for k, e in r.items()} for a, r in results.items()},
        "units": {"translation_m": "metres", "rotation_6d_l1": "unitless (mean |6D difference|)", "rotation_deg": "degrees (geodesic)"},
        "markdown": md,
    }
    run.root.joinpath("eval.md").write_text(md + "\n")
    run.write_json(run.eval_json, {k: v for k, v in out.items() if k != "markdown"})
    return out


@task(name="evaluate-policy", cache_policy=NO_CACHE, persist_result=False)
def evaluate_task(data: str, model_dir: str) -> dict[str, Any]:
    """Prefect task around `evaluate_run`."""
    return evaluate_run(data, model_dir)


@flow(name="embodiswap-evaluate", log_prints=False)
def evaluate_flow(data: str, model_dir: str) -> dict[str, Any]:
    """Evaluate a model folder on its held-out clips of `data`."""
    return evaluate_task(data, model_dir)


# --------------------------------------------------------------------------- the backbone comparison


class CompareRequest(BaseModel):
    """What `embodiswap compare-backbones` is asked for."""

    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True, frozen=True)

    data: str
    """Path of the Zarr dataset made by `embodiswap run`."""
    out: str
    """Folder for the table, the chart and one model folder per backbone and action."""
    backbones: list[str] = list(TABLE_I)
    """Backbones to compare (default: the paper's Table I rows)."""
    actions: list[str] = []
    """Actions (default: every action with enough labelled clips)."""
    weights: list[str] = []
    """Local weights as NAME=PATH, e.g. vjepa-l=/ckpt/vitl16.pth.tar,octo=/features/octo."""
    random_weights: bool = False
    """Run backbones that have no weights with random weights (said in every row)."""
    probe_dim: int = 384
    """Width of the attention probe."""
    held_out: float = 0.2
    """Fraction of each action's clips held out (at least one)."""
    split_seed: int = 0
    """Seed of the split by clip (the same split for every backbone)."""
    threads: int = 0
    """torch CPU threads (0: torch's default)."""
    device: str = "auto"
    """Where to train: auto (cuda when there is one, else cpu), cpu, cuda, ..."""


def _weights_map(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not path:
            raise ValueError(f"--weights {item!r} is not NAME=PATH")
        out[name] = path
    return out


def compare_row(req: CompareRequest, settings: TrainSettings, backbone: str, actions: list[str]) -> dict[str, Any]:
    """Train and evaluate one backbone's probe on every action; a backbone that cannot run is a reason."""
    from embodiswap.models.optional import MissingDependencyError
    from embodiswap.models.policy.checkpoint import CheckpointMismatchError

    weights = _weights_map(req.weights).get(backbone)
    row: dict[str, Any] = {"backbone": backbone, "weights": weights, "actions": {}, "reason": None, "pretrained": None}
    if backbone not in BACKBONES:
        row["reason"] = f"unknown backbone; known: {', '.join(sorted(BACKBONES))}"
        return row
    for action in actions:
        treq = TrainRequest(data=req.data, action=action, out=str(Path(req.out) / backbone / action), backbone=backbone,
                            checkpoint=weights, random_weights=req.random_weights, inputs="none", probe_dim=req.probe_dim,
                            held_out=req.held_out, split_seed=req.split_seed, threads=req.threads,
                            device=req.device)
        try:
            split = split_task.fn(treq)
            summary = fit(treq, settings, split, quiet=True)
            ev = evaluate_run(req.data, treq.out, settings.batch_size, req.device)
        except MissingWeightsError as exc:
            what = str(exc).split("; pass ")[0]
            row["reason"] = f"{what}; pass --weights {backbone}=PATH" + ("" if BACKBONES[backbone][0].endswith("PrecomputedBackbone") else ", or --random-weights")
            return row
        except (MissingDependencyError, CheckpointMismatchError, FileNotFoundError) as exc:
            row["reason"] = str(exc).splitlines()[0]
            return row
        except Exception as exc:  # recorded on the row: the comparison goes on with the other backbones
            row["reason"] = f"failed: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            return row
        row["pretrained"] = summary["pretrained"]
        row["actions"][action] = ev["results"][action]
    return row


@task(name="compare-backbone", cache_policy=NO_CACHE, persist_result=False)
def compare_row_task(req: CompareRequest, settings: TrainSettings, backbone: str, actions: list[str]) -> dict[str, Any]:
    """Prefect task around `compare_row`."""
    return compare_row(req, settings, backbone, actions)


def comparison_markdown(rows: list[dict], actions: list[str], synthetic: bool, epochs: int) -> str:
    """The comparison in Table I form: translation m / rotation 6D L1 per action, and the composite."""
    lines = [
        f"Frozen-backbone comparison (probe only, no proprioception or location), {epochs} epochs; cells: translation m / "
        f"rotation 6D L1 (unitless) / rotation deg; data: {'synthetic' if synthetic else 'real'}",
        "",
        "| backbone | weights | " + " | ".join(actions) + " | composite trans | composite rot | note |",
        "|---|---|" + "---|" * len(actions) + "---|---|---|",
    ]

    def cells(per_action: dict[str, dict]) -> list[str]:
        out = []
        for a in actions:
            e = per_action.get(a)
            out.append("-" if e is None else f"{e['translation_m']:.3f} / {e['rotation_6d_l1']:.3f} / {e['rotation_deg']:.1f}")
        got = [per_action[a] for a in actions if a in per_action]
        comp_t = f"{np.mean([e['translation_m'] for e in got]):.3f}" if got else "-"
        comp_r = f"{np.mean([e['rotation_6d_l1'] for e in got]):.3f}" if got else "-"
        return out + [comp_t, comp_r]

    for r in rows:
        if r["reason"]:
            lines.append(f"| {r['backbone']} | {'-' if r['pretrained'] is None else ('pretrained' if r['pretrained'] else 'random weights')} | "
                         + " | ".join("-" for _ in actions) + f" | - | - | not run: {r['reason'].replace('|', '/')} |")
        else:
            model = {a: v["model"] for a, v in r["actions"].items()}
            lines.append(f"| {r['backbone']} | {'pretrained' if r['pretrained'] else 'random weights'} | " + " | ".join(cells(model)) + " |  |")
    done = [r for r in rows if not r["reason"]]
    if done:
        for key, name in (("no_motion", "no motion (baseline)"), ("train_mean", "train mean (baseline)")):
            base = {a: v[key] for a, v in done[0]["actions"].items()}
            lines.append(f"| {name} | - | " + " | ".join(cells(base)) + " | same held-out frames |")
    return "\n".join(lines)


def comparison_chart(rows: list[dict], path: Path, synthetic: bool) -> Path:
    """Bar chart of the composite translation and rotation errors per backbone (baselines as lines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(max(7, 0.6 * len(rows) + 3), 4), dpi=100)
    names = [r["backbone"] for r in rows]
    done = [r for r in rows if not r["reason"]]
    for ax, key, title in ((axes[0], "translation_m", "translation error (m)"), (axes[1], "rotation_6d_l1", "rotation error (6D L1)")):
        vals = [np.mean([v["model"][key] for v in r["actions"].values()]) if not r["reason"] else 0.0 for r in rows]
        colors = ["C0" if not r["reason"] and r["pretrained"] else ("C7" if not r["reason"] else "white") for r in rows]
        ax.bar(range(len(rows)), vals, color=colors, edgecolor="0.3")
        bases = {b: float(np.mean([v[b][key] for v in done[0]["actions"].values()])) for b in ("no_motion", "train_mean")} if done else {}
        top = max(vals + list(bases.values()) + [1e-6])
        for i, r in enumerate(rows):
            if r["reason"]:
                ax.text(i, 0.03 * top, "not run", ha="center", va="bottom", fontsize=7, rotation=90, color="0.4")
        for (base, value), style in zip(bases.items(), ("--", ":")):
            ax.axhline(value, ls=style, color="C3", label=base.replace("_", " ") + " (baseline)")
        if bases:
            ax.legend(fontsize=7)
        ax.set_xticks(range(len(rows)), names, rotation=60, ha="right", fontsize=7)
        ax.set_title(title, fontsize=9)
    fig.suptitle(f"frozen backbones, probe only; grey bars: random weights; data: {'synthetic' if synthetic else 'real'}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


@flow(name="embodiswap-compare-backbones", log_prints=False)
def compare_flow(request: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
    """The frozen-backbone comparison: one row per backbone, a markdown table and a bar chart.

    Args:
        request: a `CompareRequest` as a dict.
        settings: a `TrainSettings` as a dict (its `train` is forced to "probe").
    """
    req = CompareRequest.model_validate(request)
    s = TrainSettings.model_validate({**settings, "train": "probe"})
    listing = usable_clips(open_dataset(req.data))
    actions = req.actions or [a for a, ids in sorted(listing.by_action.items()) if len(ids) >= 2]
    if not actions:
        raise TrainingError(f"dataset {req.data} has no action with 2 or more labelled clips to compare backbones on")
    synthetic = all(listing.sources.get(c) == "synthetic" for a in actions for c in listing.by_action.get(a, []))
    out = Path(req.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [compare_row_task(req, s, b, actions) for b in req.backbones]
    md = comparison_markdown(rows, actions, synthetic, s.epochs)
    (out / "comparison.md").write_text(md + "\n")
    chart = comparison_chart(rows, out / "comparison.png", synthetic)
    result = {"actions": actions, "synthetic": synthetic, "epochs": s.epochs, "rows": rows, "markdown": md,
              "table": str(out / "comparison.md"), "chart": str(chart)}
    (out / "comparison.json").write_text(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2, default=str))
    return result


__all__ = [
    "CompareRequest", "TrainRequest", "TrainingError", "compare_flow", "evaluate_flow", "evaluate_run", "fit",
    "load_trained", "split_clips", "train_flow",
]  # fmt: skip
