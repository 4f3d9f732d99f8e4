"""The policy flows: train, evaluate, and the frozen-backbone comparison (Prefect).

- `train_flow`: split the clips of one action by clip (seeded, recorded in `split.json`), then
  `models.policy.trainer.Trainer` trains with the paper's recipe (`TrainSettings`), a checkpoint
  after every epoch, resumed by running the same command again; the loss curve as a PNG and in a
  Rerun recording (`models.policy.report`).
- `evaluate_flow`: the held-out clips' errors beside the no-motion and training-mean baselines on
  the same frames, as a Table I style markdown table.
- `compare_flow`: one probe per backbone and action (frozen backbone, no proprioception or
  location), a row per backbone; a backbone that cannot run here is a row with the reason.

Every table says whether the backbone weights were pretrained or random and whether the data is
synthetic. The model folder's files are described in `storage.policy_data`. This module wires
the dataset, the model folder and the console to the training code of `models.policy`; it holds
no training loop, checkpoint format or table layout of its own.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from prefect import flow, task
from prefect.cache_policies import NO_CACHE
from pydantic import BaseModel, ConfigDict, Field

from embodiswap.models.policy.augment import AugmentSettings
from embodiswap.models.policy.backbones import BACKBONES, TABLE_I
from embodiswap.models.policy.data import PolicyFrames, split_by_clip
from embodiswap.models.policy.metrics import comparison_markdown, errors_with_baselines, table_markdown
from embodiswap.models.policy.policy import Policy, PolicySpec, TrainSettings
from embodiswap.models.policy.probe import NO_EXTRA_INPUTS, ActionInputs, InputMode, ProbeSettings, action_inputs
from embodiswap.models.policy.report import LossRecording, comparison_chart, honesty, plot_losses
from embodiswap.models.policy.trainer import (
    Trainer,
    TrainingError,
    load_finished,
    predict_all,
    resolve_device,
    run_key,
)
from embodiswap.models.registry import UnknownBackendError
from embodiswap.models.weights import MissingWeightsError
from embodiswap.storage.policy_data import LabelledClip, PolicyRunDir, open_dataset, read_labelled_clip, usable_clips

# Our CPU size has no released weights to load: it runs with random weights without being asked
# (and says so). Every other backbone needs --checkpoint FILE or --random-weights.
RANDOM_BY_DEFAULT = ("vjepa-tiny", "vjepa-tiny+T")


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
    inputs: Literal["paper", "none", "all", "progress"] = "paper"
    """Extra probe inputs: the paper's per-action proprioception/location table, none (placeholders, as in the backbone comparison), all (proprioception for every action, place included; location as the paper's table), or progress (as all, and open, close and cut read where the action began, labels/start, in place of their placeholder location)."""
    location_frame: Literal["camera", "gripper"] = "camera"
    """The frame of the probe's location token: camera (the paper's l_0, as stored) or gripper (the same point in the current gripper frame, the frame of the label's translation)."""
    location_unit_m: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    """The probe's location token reads the point in units of this many metres (0.1: decimetres; see models.policy.probe.ActionInputs)."""
    probe_dim: int = Field(384, ge=1)
    """Width of the attention probe."""
    held_out: float = Field(0.2, gt=0.0, lt=1.0)
    """Fraction of each action's clips held out for evaluation (at least one clip)."""
    split_seed: int = 0
    """Seed of the held-out split by clip."""
    threads: int = Field(0, ge=0)
    """torch CPU threads (0: torch's default)."""
    device: str = "auto"
    """Where to train: auto (cuda when there is one, else cpu), cpu, cuda, cuda:1, ..."""
    restart: bool = False
    """Discard the model folder's checkpoint and start again instead of resuming."""
    images: Literal["composite", "source"] = "composite"
    """Learn from the robot composites, or from the raw human frames (source/rgb: the zero-shot ablation)."""


RESUME_IGNORES = ("restart", "threads", "device", "data", "out")
"""Request fields a checkpoint may be resumed across (bookkeeping, not what is trained)."""


def resume_fields(request: dict) -> dict:
    """The part of a train request that must match for a model folder's checkpoint to resume."""
    return {k: v for k, v in request.items() if k not in RESUME_IGNORES}


def random_allowed(req: TrainRequest) -> bool:
    """Whether the backbone may be built with random weights."""
    return req.random_weights or req.backbone in RANDOM_BY_DEFAULT


def probe_inputs(req: TrainRequest) -> ActionInputs:
    """The probe's extra inputs for the request."""
    if req.inputs == "none":
        return NO_EXTRA_INPUTS
    paper = action_inputs(req.action).model_copy(update={"location_frame": req.location_frame, "location_unit_m": req.location_unit_m})
    if req.inputs == "paper":
        return paper
    extra = {"proprio": InputMode.USE}
    if req.inputs == "progress" and paper.location is InputMode.PLACEHOLDER:
        extra["location"] = InputMode.START
    return paper.model_copy(update=extra)


def location_array(inputs: ActionInputs) -> str:
    """What the clips' `location` must hold for these inputs (`read_labelled_clip(location=...)`)."""
    return "start" if inputs.location is InputMode.START else "location"


def _console():
    from rich.console import Console

    return Console(width=None if sys.stdout.isatty() else 130, highlight=False)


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


def load_trained(run: PolicyRunDir) -> tuple[Policy, dict, dict]:
    """The trained policy of a model folder, its config, and what was loaded (final or last checkpoint)."""
    config = run.read_json(run.config)
    policy = build_from_config(config)
    return policy, config, load_finished(policy, run)


# --------------------------------------------------------------------------- training


def read_clips(data: str, ids: list[str], frames: bool = True, images: str = "composite",
               location: str = "location") -> list[LabelledClip]:
    """Read the given clips of a dataset (`images`: "composite" frames, or the raw "source" ones;
    `location`: see `read_labelled_clip`)."""
    ds = open_dataset(data)
    return [read_labelled_clip(ds, c, frames=frames, images=images, location=location) for c in ids]


def label_lookahead_s(clips: list[LabelledClip]) -> float | None:
    """The labels' look-ahead in seconds (a deployed policy steps at this period), or None when
    the clips disagree or record none (a mixed dataset: the deployment must be told)."""
    values = {round(c.lookahead_frames / c.fps, 4) for c in clips if c.lookahead_frames > 0 and c.fps > 0}
    return values.pop() if len(values) == 1 else None


def make_frames(policy: Policy, clips: list[LabelledClip], train: bool, seed: int) -> PolicyFrames:
    """The torch Dataset for a policy's backbone (its input size and kind)."""
    info = policy.backbone.info
    bank = policy.backbone.bank if info.input == "features" else None
    return PolicyFrames(clips, AugmentSettings(out_size=info.img_size or 224), train=train, seed=seed,
                        clip_frames=info.clip_frames, features=bank)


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


def fit(req: TrainRequest, settings: TrainSettings, split: dict, quiet: bool = False,
        on_epoch: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Train (or resume) into the model folder with `models.policy.trainer.Trainer`; returns the run's summary.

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
    same = resume_fields(req.model_dump())
    config["key"] = run_key({"request": same, "settings": settings.model_dump(), "spec": config["spec"], "split": split["held_out"]})
    device = resolve_device(req.device)
    policy = build_from_config(config).to(device)
    info = policy.describe()
    synthetic = all(s == "synthetic" for s in split["sources"].values())
    config.update(policy=info, synthetic=synthetic, honesty=honesty(info["pretrained"], synthetic, split["sources"]))

    loc = location_array(spec.inputs)
    train_clips = read_clips(req.data, split["train"], images=req.images, location=loc)
    held_clips = read_clips(req.data, split["held_out"], images=req.images, location=loc)
    config["lookahead_s"] = label_lookahead_s(train_clips + held_clips)
    train_ds = make_frames(policy, train_clips, train=True, seed=settings.seed)
    held_ds = make_frames(policy, held_clips, train=False, seed=settings.seed)
    if len(train_ds) == 0:
        raise TrainingError(f"the training clips {split['train']} have no valid frame")
    trainer = Trainer(policy, settings, train_ds, held_ds, run, config["key"], device)
    if req.restart:
        trainer.discard()
        run.summary.unlink(missing_ok=True)
    resumed = trainer.resume(lambda: _settings_diff(run, same, settings))
    run.write_json(run.config, config)

    label = f"{req.backbone} ({config['honesty']}), action {req.action}, train {settings.train}"
    if not quiet:
        console.print(f"[bold]train[/] {label}: {len(train_clips)} clips / {len(train_ds)} frames, held out "
                      f"{len(held_clips)} clips / {len(held_ds)} frames; {settings.epochs} epochs x {trainer.steps_per_epoch} steps, "
                      f"batch {settings.batch_size}" + (f"; resuming after epoch {resumed}" if resumed else ""))
    rec = LossRecording(run.recording, run.root.name, trainer.history)
    bars = _Bars(settings.epochs, trainer.start_epoch, trainer.steps_per_epoch)

    def step_done(step: int, loss: float) -> None:
        rec.step(step, loss)
        bars.step(loss)

    def epoch_done(entry: dict) -> None:
        rec.epoch(entry)
        plot_losses(trainer.history, run.loss_png, label)
        held = entry["held_out_l1"]
        note = f"train L1 {entry['train_l1']:.4f}" + (f", held-out L1 {held:.4f}" if held is not None else "")
        bars.epoch(note)
        if not quiet:
            console.print(f"  epoch {entry['epoch']}/{settings.epochs}: {note}, lr {entry['lr']:.2e}, {entry['seconds']:.1f} s")
        if on_epoch:
            on_epoch(entry["epoch"])

    try:
        history = trainer.fit(on_step=step_done, on_epoch=epoch_done)
    finally:
        bars.close()
        rec.flush()
    trainer.save_model()
    plot_losses(history, run.loss_png, label)
    ep = history["epochs"]
    samples, train_s = trainer.samples, trainer.train_seconds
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


def _settings_diff(run: PolicyRunDir, same: dict, settings: TrainSettings) -> str:
    """What differs between the folder's recorded run and this one: {option: (recorded, asked)}."""
    old = run.read_json(run.config) if run.config.is_file() else {}
    diff = {k: (old.get("request", {}).get(k), v) for k, v in same.items() if old.get("request", {}).get(k) != v}
    diff.update({k: (old.get("settings", {}).get(k), v) for k, v in settings.model_dump().items()
                 if old.get("settings", {}).get(k) != v})
    return str(diff) if diff else ""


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
    held = read_clips(data, split["held_out"], images=config["request"].get("images", "composite"),
                      location=location_array(policy.inputs))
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
        f"proprio {info['proprio']}, location {info['location']} ({info.get('location_frame', 'camera')} frame); backbone weights: "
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
    probe_dim: int = Field(384, ge=1)
    """Width of the attention probe."""
    held_out: float = Field(0.2, gt=0.0, lt=1.0)
    """Fraction of each action's clips held out (at least one)."""
    split_seed: int = 0
    """Seed of the split by clip (the same split for every backbone)."""
    threads: int = Field(0, ge=0)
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
