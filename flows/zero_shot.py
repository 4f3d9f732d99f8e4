"""The paper's zero-shot experiment (Table II) in simulation, as one resumable Prefect flow.

    synthetic human demonstrations -> `embodiswap run` composites (annotation backends)
      -> per action: a policy trained on the composites, and the same recipe on the same clips'
         raw human frames (`source/rgb`: the ablation the paper's argument rests on)
      -> held-out forecasting errors of both (Table I form) against no-motion and train-mean
      -> closed-loop rollouts of both, of `scripted` and of `no-motion` on the simulated UR10
      -> DIR/table.md (successes / trials with 95% Wilson intervals), DIR/success.png, DIR/result.json

Every stage is cached under DIR by a key of its inputs: the dataset run resumes by its own step
markers; a training run resumes from its checkpoint and is skipped when its model is final; an
evaluation is kept beside its model; each rollout trial is a JSON file keyed by the policy (the
model file's hash), the task settings and the trial's seed. So a crash resumes where it stopped,
and changing the trial count runs only the new trials.

Defaults (chosen for a 2-core CPU, see `ZeroShotSettings`): vjepa-tiny has no released weights, so
its frozen encoder is random; the predictor and the probe are trained (the paper's robot recipe).
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any, Literal

from prefect import flow, task
from prefect.cache_policies import NO_CACHE
from pydantic import BaseModel, ConfigDict, Field, field_validator

from embodiswap.robots.sim.tasks import SIM_TASKS, SIM_VERSION

VARIANTS = {"composited": "composite", "human": "source"}
"""Model variants: what each is trained on (`embodiswap train --images`)."""
BASELINES = ("scripted", "no-motion")
ZERO_SHOT_VERSION = "1"
DATA_OVERRIDES = {"placement": {"cover_actor": False}}
"""Pipeline settings of the experiment's composites: the robot's base is placed by reach alone, as
the simulator places it (`robots.sim.env`: a simulated trial has no human whose arm the robot could
cover), so the policy sees the robot where its training data shows it."""


class ZeroShotSettings(BaseModel):
    """What `embodiswap zero-shot` runs; the CLI's options are built from these fields."""

    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True, frozen=True)

    out: str
    """Experiment folder: data.zarr, models/, rollouts/, table.md, success.png, result.json."""
    actions: list[str] = Field(default_factory=lambda: list(SIM_TASKS))
    """Actions (tasks) to run, comma-separated."""
    clips: int = 12
    """Synthetic demonstrations per action (20%, two, are held out for the forecasting errors)."""
    frames: int = 36
    """Frames per demonstration (1.2 s at 30 fps)."""
    size: str = "320x240"
    """Frame size of the demonstrations, the composites and the simulated camera."""
    seed: int = 0
    """Seed of the demonstrations; rollout trials use seeds 1000 + k (never a demonstration's scene)."""
    trials: int = 20
    """Closed-loop trials per task and policy."""
    robot: str = "ur10_2f85"
    """The robot the composites show and the simulation drives."""
    backbone: str = "vjepa-tiny"
    """Policy backbone (vjepa-tiny: the V-JEPA architecture at CPU size, random weights)."""
    epochs: int = 30
    """Training epochs per model."""
    batch_size: int = 16
    """Training batch size (16: on the check's open data 0.016 m held out at 16 against 0.017 at the paper's 32)."""
    lr: float = Field(1e-3, gt=0.0, allow_inf_nan=False)
    """Peak learning rate (the paper's)."""
    train: Literal["predictor+probe", "probe", "all"] = "predictor+probe"
    """What is trained: predictor+probe (the paper's robot recipe; the encoder is frozen), probe, or all (end to end)."""
    inputs: Literal["progress", "all", "paper", "none"] = "progress"
    """Probe inputs: progress (proprioception for every action; open, close and cut read where the action began, labels/start, in place of the paper's placeholder location), all (the same with the placeholder), paper (the paper's table: no proprioception for place), none."""
    location_frame: Literal["camera", "gripper"] = "gripper"
    """The probe's location token: in the current gripper frame, the frame of the label's translation (camera: the paper's l_0 as stored)."""
    location_unit_m: float = Field(0.02, gt=0.0, allow_inf_nan=False)
    """Units of the location token, metres (0.02: the start point moves a few centimetres in a demonstration, which in metres is lost beside the layer's bias)."""
    label_norm: Literal["standardise", "none"] = "standardise"
    """The probe regresses the labels standardised per number (standardise) or as they are (none: the paper's L1)."""
    held_out: float = Field(0.2, gt=0.0, lt=1.0)
    """Fraction of each action's clips held out of training for the forecasting errors."""
    threads: int = Field(1, ge=1)
    """torch CPU threads (one ran fastest on a shared 2-core machine)."""
    device: str = "auto"
    """Where the policies train and run: auto, cpu, cuda."""

    @field_validator("actions", mode="before")
    @classmethod
    def _split(cls, v):
        return [a.strip() for a in v.split(",") if a.strip()] if isinstance(v, str) else v

    @field_validator("actions")
    @classmethod
    def _known(cls, v: list[str]) -> list[str]:
        bad = [a for a in v if a not in SIM_TASKS]
        if bad or not v:
            raise ValueError(f"unknown action(s) {bad or v}; choose from {', '.join(SIM_TASKS)}")
        return v

    @field_validator("size")
    @classmethod
    def _size(cls, v: str) -> str:
        from embodiswap.storage.sources.synthetic import synthetic_size

        return synthetic_size(v)

    @field_validator("backbone")
    @classmethod
    def _backbone(cls, v: str) -> str:
        from embodiswap.flows.policy import RANDOM_BY_DEFAULT

        if v not in RANDOM_BY_DEFAULT:
            raise ValueError(f"{v!r} cannot be trained here: the experiment has no weights option, so its backbone is "
                             f"one that may run with random weights ({', '.join(RANDOM_BY_DEFAULT)})")
        return v

    @field_validator("clips")
    @classmethod
    def _clips(cls, v: int) -> int:
        if v < 3:
            raise ValueError(f"clips must be at least 3 per action (training clips plus a held-out one), got {v}")
        return v

    @field_validator("trials", "epochs", "batch_size", "frames")
    @classmethod
    def _positive(cls, v: int) -> int:
        if v < 1:
            raise ValueError(f"must be at least 1, got {v}")
        return v

    @property
    def root(self) -> Path:
        return Path(self.out)

    @property
    def data(self) -> Path:
        return self.root / "data.zarr"

    def model_dir(self, action: str, variant: str) -> Path:
        return self.root / "models" / f"{action}-{variant}"

    @property
    def width_height(self) -> tuple[int, int]:
        from embodiswap.storage.video import parse_size

        return parse_size(self.size)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


class _Stage:
    """A JSON record DIR/stages/<name>.json holding a stage's key and result."""

    def __init__(self, s: ZeroShotSettings, name: str, key: str) -> None:
        self.path, self.key = s.root / "stages" / f"{name}.json", key

    def cached(self) -> Any | None:
        if self.path.is_file():
            try:
                rec = json.loads(self.path.read_text())
            except (OSError, json.JSONDecodeError):
                return None
            if rec.get("key") == self.key:
                return rec["result"]
        return None

    def save(self, result: Any) -> Any:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".partial")
        tmp.write_text(json.dumps({"key": self.key, "result": result}, indent=1))
        tmp.replace(self.path)
        return result


# --------------------------------------------------------------------------- stages


@task(name="zero-shot-data", cache_policy=NO_CACHE, persist_result=False)
def data_stage(s: ZeroShotSettings) -> dict:
    """Synthetic demonstrations of every action, composited with the robot (`embodiswap run`)."""
    from embodiswap.flows.commands.run import execute
    from embodiswap.models.policy.trainer import run_key  # (imports torch: not at module load, for --help)
    from embodiswap.flows.requests import RunRequest

    args = {"out": str(s.data), "robot": s.robot, "source": "synthetic", "actions": s.actions, "clips": s.clips,
            "frames": str(s.frames), "size": s.size, "seed": s.seed}
    stage = _Stage(s, "data", run_key([ZERO_SHOT_VERSION, args, DATA_OVERRIDES]))
    if (done := stage.cached()) is not None and s.data.is_dir():
        return done
    _say(f"zero-shot: composites of {s.clips} synthetic demonstrations x {len(s.actions)} actions -> {s.data}")
    summary = execute(RunRequest(**args), DATA_OVERRIDES)
    failed = {c: v for c, v in summary.get("clips", {}).items() if v.get("state") == "failed"}
    result = {"clips": len(summary.get("clips", {})), "failed": sorted(failed)}
    if failed:
        _say(f"zero-shot: {len(failed)} clips failed in the pipeline: {', '.join(sorted(failed))} (see embodiswap info {s.data})")
        return result
    return stage.save(result)


def _holds_other_run(out: Path, request: dict, settings: dict) -> bool:
    """Whether a model folder holds a training run whose request or recipe differ from these."""
    from embodiswap.flows.policy import resume_fields

    try:
        config = json.loads((out / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return resume_fields(config.get("request", {})) != resume_fields(request) or config.get("settings") != settings


@task(name="zero-shot-train", cache_policy=NO_CACHE, persist_result=False)
def train_stage(s: ZeroShotSettings, action: str, variant: str) -> dict:
    """One policy per action and variant: the recipe on composites or on the raw human frames."""
    from embodiswap.flows.policy import TrainRequest, train_flow
    from embodiswap.models.policy.trainer import run_key  # (imports torch: not at module load, for --help)
    from embodiswap.models.policy.policy import TrainSettings

    out = s.model_dir(action, variant)
    req = TrainRequest(data=str(s.data), action=action, out=str(out), backbone=s.backbone, images=VARIANTS[variant],
                       inputs=s.inputs, location_frame=s.location_frame,
                       location_unit_m=s.location_unit_m, held_out=s.held_out, threads=s.threads, device=s.device)
    settings = TrainSettings(epochs=s.epochs, batch_size=s.batch_size, lr=s.lr, train=s.train, label_norm=s.label_norm)
    stage = _Stage(s, f"train-{action}-{variant}", run_key([ZERO_SHOT_VERSION, req.model_dump(), settings.model_dump()]))
    model = out / "model.pt"
    if (done := stage.cached()) is not None and model.is_file() and done.get("model_hash") == _file_hash(model):
        return done
    if _holds_other_run(out, req.model_dump(), settings.model_dump()):
        # the experiment's own folder, trained with settings this run changed (epochs, inputs, ...):
        # start that model again; a run with the same settings resumes its checkpoint instead
        _say(f"zero-shot: {out} was trained with other settings; training it again")
        req = req.model_copy(update={"restart": True})
    _say(f"zero-shot: training {action} on {variant} frames -> {out}")
    summary = train_flow(request=req.model_dump(), settings=settings.model_dump())
    return stage.save({"model_dir": str(out), "model_hash": _file_hash(model),
                       "summary": {k: v for k, v in summary.items() if isinstance(v, (int, float, str, bool))}})


@task(name="zero-shot-evaluate", cache_policy=NO_CACHE, persist_result=False)
def evaluate_stage(s: ZeroShotSettings, action: str, variant: str, model_hash: str) -> dict:
    """Held-out forecasting errors of one model beside the no-motion and train-mean baselines."""
    from embodiswap.flows.policy import evaluate_run
    from embodiswap.models.policy.trainer import run_key  # (imports torch: not at module load, for --help)

    stage = _Stage(s, f"evaluate-{action}-{variant}", run_key([ZERO_SHOT_VERSION, model_hash]))
    if (done := stage.cached()) is not None:
        return done
    out = evaluate_run(str(s.data), str(s.model_dir(action, variant)), device=s.device)
    return stage.save({"results": out["results"][action], "honesty": out["honesty"], "frames": out["frames"],
                       "held_out_clips": out["held_out_clips"]})


def _trial_path(s: ZeroShotSettings, action: str, policy: str, seed: int, key: str) -> Path:
    return s.root / "rollouts" / action / policy / f"seed{seed}-{key}.json"


@task(name="zero-shot-rollouts", cache_policy=NO_CACHE, persist_result=False)
def rollout_stage(s: ZeroShotSettings, action: str, policy: str, model_hash: str | None) -> dict:
    """`trials` closed-loop trials of one policy on one task; each trial cached on its own."""
    from embodiswap.flows.sim import rollout, wilson_interval
    from embodiswap.models.policy.trainer import run_key  # (imports torch: not at module load, for --help)

    spec = policy if policy in BASELINES else str(s.model_dir(action, policy))
    key = run_key([ZERO_SHOT_VERSION, SIM_VERSION, action, policy, model_hash, s.robot, s.size, s.frames])
    results = []
    first_new = None
    for k in range(s.trials):
        seed = 1000 + k
        path = _trial_path(s, action, policy, seed, key)
        if path.is_file():
            results.append(json.loads(path.read_text()))
            continue
        first_new = first_new if first_new is not None else k
        out = rollout(action, spec, trials=1, seed=seed, robot=s.robot, size=s.width_height, demo_frames=s.frames,
                      device="cpu" if s.device == "auto" else s.device, progress=True,
                      record_dir=str(s.root / "recordings" / action / policy))
        trial = out["trials"][0]
        trial["timing_s_per_step"] = out["timing_s_per_step"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(trial))
        results.append(trial)
    n_ok = sum(bool(r["success"]) for r in results)
    lo, hi = wilson_interval(n_ok, len(results))
    if first_new is None:
        _say(f"zero-shot: {action} / {policy}: {n_ok}/{len(results)} (all trials from the cache)")
    return {"success_rate": n_ok / len(results), "successes": n_ok, "trials": len(results), "wilson_95": [lo, hi],
            "failures": sorted({r["reason"].split(":")[0] for r in results if not r["success"]})}


# --------------------------------------------------------------------------- reports


def table_markdown(s: ZeroShotSettings, rollouts: dict, errors: dict, honesty: str, seconds: float) -> str:
    """DIR/table.md: Table II (successes / trials, Wilson 95%) and Table I (forecasting errors)."""
    acts = s.actions
    rows = [("composited", "policy trained on EmbodiSwap composites"), ("human", "same recipe on raw human frames"),
            ("scripted", "scripted (simulator state; upper bound)"), ("no-motion", "no motion (lower bound)")]
    lines = [f"# Zero-shot in simulation: {s.robot}, {len(acts)} tasks, {s.trials} trials each",
             "",
             f"Policies trained only on composited synthetic human demonstrations ({s.clips} clips x {s.frames} frames per action, "
             f"{s.size}), {s.backbone} ({honesty}), {s.epochs} epochs, trained: {s.train}. Rollouts: PyBullet, trial seeds 1000+k.",
             "",
             "## Table II form: successes / trials (95% Wilson interval)",
             "",
             "| policy | " + " | ".join(acts) + " | total |",
             "|---|" + "---|" * (len(acts) + 1)]
    for key, label in rows:
        cells, tot_ok, tot_n = [], 0, 0
        for a in acts:
            r = rollouts[key][a]
            lo, hi = r["wilson_95"]
            cells.append(f"{r['successes']}/{r['trials']} ({lo:.2f}-{hi:.2f})")
            tot_ok, tot_n = tot_ok + r["successes"], tot_n + r["trials"]
        from embodiswap.flows.sim import wilson_interval

        lo, hi = wilson_interval(tot_ok, tot_n)
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {tot_ok}/{tot_n} ({lo:.2f}-{hi:.2f}) |")
    lines += ["", "## Table I form: held-out forecasting error (translation m / rotation 6D L1 / rotation deg)", "",
              "| predictor | " + " | ".join(acts) + " |", "|---|" + "---|" * len(acts)]

    def cell(e: dict) -> str:
        return f"{e['translation_m']:.3f} / {e['rotation_6d_l1']:.3f} / {e['rotation_deg']:.1f}"

    for label, variant, which in (("composited model", "composited", "model"), ("human-frames model", "human", "model"),
                                  ("no motion (composited held-out frames)", "composited", "no_motion"),
                                  ("train mean (composited)", "composited", "train_mean")):
        lines.append(f"| {label} | " + " | ".join(cell(errors[variant][a]["results"][which]) for a in acts) + " |")
    lines += ["", "Translation is the mean L2 error of the relative pose's translation; '6D L1' the mean absolute error over "
              "the 6 rotation numbers (the paper's likely unitless metric); 'deg' the mean geodesic angle. Each model is "
              "evaluated on the held-out clips' frames of its own kind (composites or raw frames).",
              "", f"Wall time of this run (stages run now, cached stages excluded): {seconds / 60:.1f} min."]
    return "\n".join(lines) + "\n"


def success_chart(s: ZeroShotSettings, rollouts: dict, path: Path, honesty: str = "") -> Path:
    """DIR/success.png: success rate per task and policy with Wilson intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = ["composited", "human", "scripted", "no-motion"]
    colours = ["#2a7ab9", "#d9822b", "#7a7a7a", "#c0c0c0"]
    x = np.arange(len(s.actions))
    w = 0.2
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(s.actions), 3.6), dpi=120)
    for i, (k, c) in enumerate(zip(keys, colours)):
        rate = np.array([rollouts[k][a]["success_rate"] for a in s.actions])
        lo = np.array([rollouts[k][a]["wilson_95"][0] for a in s.actions])
        hi = np.array([rollouts[k][a]["wilson_95"][1] for a in s.actions])
        err = np.clip([rate - lo, hi - rate], 0.0, None)  # (Wilson bounds can cross the rate by rounding)
        ax.bar(x + (i - 1.5) * w, rate, w, color=c, label=k, yerr=err, capsize=2, error_kw={"lw": 0.8})
    ax.set_xticks(x, s.actions)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title(f"Zero-shot in simulation ({s.trials} trials; {s.backbone}: {honesty or 'synthetic data'})", fontsize=9)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.12))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


@flow(name="embodiswap-zero-shot", log_prints=False)
def zero_shot_flow(settings: dict[str, Any]) -> dict[str, Any]:
    """Run (or resume) the whole experiment; returns the result JSON (also written to DIR/result.json)."""
    t0 = time.perf_counter()
    s = ZeroShotSettings.model_validate(settings)
    s.root.mkdir(parents=True, exist_ok=True)
    data = data_stage(s)
    if data["failed"]:
        raise RuntimeError(f"{len(data['failed'])} demonstration clips failed in the pipeline ({', '.join(data['failed'])}); "
                           f"see embodiswap info {s.data}, fix, and run zero-shot again (it resumes)")
    trained: dict[str, dict[str, dict]] = {v: {} for v in VARIANTS}
    errors: dict[str, dict[str, dict]] = {v: {} for v in VARIANTS}
    for a in s.actions:
        for v in VARIANTS:
            trained[v][a] = train_stage(s, a, v)
            errors[v][a] = evaluate_stage(s, a, v, trained[v][a]["model_hash"])
    rollouts: dict[str, dict[str, dict]] = {k: {} for k in (*VARIANTS, *BASELINES)}
    for a in s.actions:
        for k in rollouts:
            rollouts[k][a] = rollout_stage(s, a, k, trained[k][a]["model_hash"] if k in VARIANTS else None)
    honesty = errors["composited"][s.actions[0]]["honesty"]
    seconds = time.perf_counter() - t0
    (s.root / "table.md").write_text(table_markdown(s, rollouts, errors, honesty, seconds))
    success_chart(s, rollouts, s.root / "success.png", honesty)
    result = {
        **{k: {a: {kk: r[kk] for kk in ("success_rate", "successes", "trials", "wilson_95", "failures")} for a, r in per.items()}
           for k, per in rollouts.items()},
        "forecasting": {v: {a: e["results"] for a, e in per.items()} for v, per in errors.items()},
        "honesty": honesty, "settings": s.model_dump(), "seconds": round(seconds, 1),
        "table": str(s.root / "table.md"), "chart": str(s.root / "success.png"),
    }
    (s.root / "result.json").write_text(json.dumps(result, indent=1))
    return result
