"""The policy: a frozen backbone (V-JEPA encoder + predictor by default) and the attention probe.

`Policy.forward(frames (B, 3, S, S), proprio (B, 4, 4), location (B, 3)) -> (B, 9)`.
The training helpers here are trainer-agnostic (no loop, no files): `make_optimizer`,
`cosine_lr`, `training_step`, and `TrainSettings` with the paper's recipe as defaults
(PAPER.md section 7). `trainer.Trainer` owns the loop and the checkpoints; the train flow
owns the data, the model folder and the console.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import nn

from embodiswap.models.policy.backbones import Backbone, build_backbone
from embodiswap.models.policy.probe import ActionInputs, AttentionProbe, ProbeSettings, scaled_l1

TrainPart = Literal["predictor+probe", "probe", "all"]


class TrainSettings(BaseModel):
    """The training recipe; the defaults are the paper's.

    Attributes:
        epochs: passes over the training frames.
        batch_size: frames per step.
        lr: peak learning rate (AdamW).
        final_lr: learning rate at the end of the cosine decay.
        weight_decay: AdamW weight decay.
        warmup_steps: linear warm-up steps before the cosine (the paper names none: 0).
        train: "predictor+probe" (robot experiments) or "probe" (the backbone comparison), the
            encoder frozen as in the paper; or "all", end to end, encoder included (for a backbone
            without released weights, whose random encoder has nothing to keep).
        grad_clip: clip the gradient norm to this (0: off; the paper names none).
        seed: seed for initialisation, sampling and augmentation.
        label_norm: "none" regresses the labels as they are (the paper: L1 on the 9 numbers);
            "standardise" has the probe predict each number standardised by the training labels'
            mean and standard deviation, so the loss weighs a centimetre of translation like the
            rotation's typical change (`probe.target_stats`); predictions come out in metres either way.
    """

    model_config = ConfigDict(frozen=True)

    epochs: int = Field(40, ge=1, description="passes over the training frames")
    batch_size: int = Field(32, ge=1, description="frames per step")
    lr: float = Field(1e-3, gt=0, description="peak learning rate (AdamW)")
    final_lr: float = Field(1e-7, ge=0, description="learning rate at the end of the cosine decay")
    weight_decay: float = Field(0.01, ge=0, description="AdamW weight decay")
    warmup_steps: int = Field(0, ge=0, description="linear warm-up steps (the paper names none)")
    train: TrainPart = Field("predictor+probe", description="'predictor+probe' or 'probe' (encoder frozen), or 'all' (end to end)")
    grad_clip: float = Field(0.0, ge=0, description="gradient-norm clip, 0 for none")
    seed: int = Field(0, description="seed for init, sampling and augmentation")
    label_norm: Literal["none", "standardise"] = Field("none", description="'none' (the paper) or 'standardise' the labels per number")


class Policy(nn.Module):
    """Backbone + attention probe, predicting the 9-number relative pose."""

    def __init__(self, backbone: Backbone, inputs: ActionInputs, probe: ProbeSettings | None = None, train: TrainPart = "predictor+probe"):
        """
        Args:
            backbone: a built backbone (see `backbones.build_backbone`).
            inputs: the action's proprio / location modes (`probe.action_inputs(action)`).
            probe: probe size.
            train: which parts learn ("all": the whole backbone too); everything else is frozen and
                kept in eval mode (so frozen BatchNorm statistics never drift).
        """
        super().__init__()
        self.backbone = backbone
        self.inputs = inputs
        self.probe = AttentionProbe(backbone.info.token_dim, probe)
        self.train_part = train
        tunable = self._tunable()
        for p in backbone.parameters():
            p.requires_grad_(False)
        for m in tunable:
            for p in m.parameters():
                p.requires_grad_(True)
        self.train(False)

    def _tunable(self) -> list[nn.Module]:
        """The backbone's modules that learn with the probe."""
        if self.train_part == "all":
            return [self.backbone]
        return self.backbone.tunable_modules() if self.train_part == "predictor+probe" else []

    def train(self, mode: bool = True) -> Policy:
        """Train mode for the learning parts only; the frozen backbone stays in eval mode."""
        super().train(mode)
        self.backbone.train(False)
        for m in self._tunable():
            m.train(mode)
        return self

    def forward(self, frames: torch.Tensor, proprio: torch.Tensor | None = None, location: torch.Tensor | None = None) -> torch.Tensor:
        """Predict the relative pose.

        Args:
            frames: the backbone's input: (B, 3, S, S) frames in [0, 1], (B, 3, T, S, S) clips, or
                (B, N, D) precomputed features (see `backbones`).
            proprio: (B, 4, 4) current gripper pose in the camera frame, metres.
            location: (B, 3) action location in the camera frame, metres.

        Returns:
            (B, 9): translation (metres) + 6D rotation of T_current^-1 T_future.
        """
        tokens = self.backbone(frames)  # (B, N, D)
        return self.probe(tokens, proprio, location, self.inputs)

    def trainable_parameters(self) -> list[nn.Parameter]:
        """The parameters the optimiser updates."""
        return [p for p in self.parameters() if p.requires_grad]

    def describe(self) -> dict[str, Any]:
        """Facts for reports: backbone, whether pretrained, parameter counts, inputs."""
        total = sum(p.numel() for p in self.parameters())
        trainable = sum(p.numel() for p in self.trainable_parameters())
        info = self.backbone.info
        return {
            "backbone": info.name,
            "pretrained": info.pretrained,
            "weights": info.weights,
            "input": info.input,
            "img_size": info.img_size,
            "train": self.train_part,
            "proprio": self.inputs.proprio.value,
            "location": self.inputs.location.value,
            "location_frame": self.inputs.location_frame,
            "parameters": total,
            "trainable_parameters": trainable,
        }


def build_policy(
    backbone: str,
    inputs: ActionInputs,
    weights: str | Path | None = None,
    allow_random: bool = False,
    probe: ProbeSettings | None = None,
    train: TrainPart = "predictor+probe",
    **backbone_settings: Any,
) -> Policy:
    """Build a policy from a backbone name (see `backbones.backbone_names()`)."""
    bb = build_backbone(backbone, weights=weights, allow_random=allow_random, **backbone_settings)
    return Policy(bb, inputs, probe, train)


def cosine_lr(step: int, total_steps: int, settings: TrainSettings) -> float:
    """Learning rate at `step` (0-based): linear warm-up, then cosine from lr to final_lr at the last step."""
    if step < settings.warmup_steps:
        return settings.lr * (step + 1) / settings.warmup_steps
    span = max(total_steps - 1 - settings.warmup_steps, 1)
    progress = min(max(step - settings.warmup_steps, 0) / span, 1.0)
    return settings.final_lr + 0.5 * (settings.lr - settings.final_lr) * (1 + math.cos(math.pi * progress))


_LEARNED_TOKENS = {"queries", "type_embed", "proprio_placeholder", "location_placeholder"}


def make_optimizer(policy: Policy, settings: TrainSettings) -> torch.optim.AdamW:
    """AdamW over the trainable parameters; no weight decay on norms, biases and learned tokens."""
    decay, no_decay = [], []
    for name, p in policy.named_parameters():
        if not p.requires_grad:
            continue
        learned_token = name.rsplit(".", 1)[-1] in _LEARNED_TOKENS or ".mask_tokens." in f".{name}"
        (no_decay if p.dim() < 2 or learned_token else decay).append(p)
    groups = [
        {"params": decay, "weight_decay": settings.weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]
    return torch.optim.AdamW(groups, lr=settings.lr)


def set_lr(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """Set the learning rate of every parameter group."""
    for g in optimizer.param_groups:
        g["lr"] = lr


def training_step(
    policy: Policy,
    optimizer: torch.optim.Optimizer,
    batch: dict[str, torch.Tensor],
    lr: float | None = None,
    grad_clip: float = 0.0,
    amp_dtype: torch.dtype | None = None,
) -> float:
    """One optimisation step on a batch; returns the L1 loss before the step (each number divided by
    the probe's target scale: the plain L1 unless the labels are standardised).

    Args:
        policy: the policy (put in train mode here).
        optimizer: from `make_optimizer`.
        batch: "frames" (backbone input), "label" (B, 9), and "proprio" (B, 4, 4) / "location" (B, 3)
            where the action uses them.
        lr: learning rate for this step (from `cosine_lr`); None keeps the optimiser's.
        grad_clip: clip the gradient norm to this (0: off).
        amp_dtype: run the forward pass under autocast in this dtype (torch.bfloat16 on GPUs);
            the loss and the backward pass stay outside it, as autocast wants.
    """
    policy.train(True)
    if lr is not None:
        set_lr(optimizer, lr)
    device_type = batch["label"].device.type
    with torch.autocast(device_type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
        pred = policy(batch["frames"], batch.get("proprio"), batch.get("location"))
    loss = scaled_l1(pred.float(), batch["label"].float(), policy.probe.target_scale)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(policy.trainable_parameters(), grad_clip)
    optimizer.step()
    return float(loss.detach())


@torch.no_grad()
def predict(policy: Policy, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Predictions (B, 9) in eval mode."""
    policy.train(False)
    return policy(batch["frames"], batch.get("proprio"), batch.get("location"))


class PolicySpec(BaseModel):
    """Everything needed to rebuild a policy (what a trained model's folder records).

    Attributes:
        backbone: registry name (see `backbones.backbone_names()`).
        action: the action it was trained for, or None (pooled or comparison runs).
        inputs: proprio / location modes.
        probe: probe size.
        train: "predictor+probe" or "probe".
        backbone_settings: extra backbone settings (e.g. {"encoder_key": "target_encoder"}).
        seed: torch seed set before building (random-weight runs rebuild the same network).
    """

    backbone: str = Field(..., description="backbone registry name")
    action: str | None = Field(None, description="action trained for (None: several)")
    inputs: ActionInputs = Field(default_factory=ActionInputs, description="proprio / location modes")
    probe: ProbeSettings = Field(default_factory=ProbeSettings, description="probe size")
    train: TrainPart = Field("predictor+probe", description="'predictor+probe', 'probe' or 'all'")
    backbone_settings: dict[str, Any] = Field(default_factory=dict, description="extra backbone settings")
    seed: int = Field(0, description="torch seed set before building")

    def build(self, weights: str | Path | None = None, allow_random: bool = False) -> Policy:
        """Build the policy (backbone weights from `weights`, or random with allow_random)."""
        torch.manual_seed(self.seed)
        return build_policy(self.backbone, self.inputs, weights, allow_random, self.probe, self.train, **self.backbone_settings)


def policy_weights(policy: Policy) -> dict[str, torch.Tensor]:
    """The tensors a trained policy's file must hold.

    With a pretrained backbone, only what training changed (the probe, and the predictor when it
    was trained): the frozen encoder comes back from its own checkpoint, so a ViT-L policy file
    is megabytes, not 1.2 GB. With random backbone weights, or trained end to end, everything.
    """
    sd = policy.state_dict()
    if not policy.backbone.info.pretrained or policy.train_part == "all":
        return {k: v.detach().clone() for k, v in sd.items()}
    keep = {f"probe.{k}" for k in policy.probe.state_dict()}
    if policy.train_part == "predictor+probe":
        for m in policy.backbone.tunable_modules():
            prefix = next(f"backbone.{n}." for n, mod in policy.backbone.named_children() if mod is m)
            keep |= {prefix + k for k in m.state_dict()}
    return {k: sd[k].detach().clone() for k in sd if k in keep}


def load_policy_weights(policy: Policy, weights: dict[str, torch.Tensor]) -> None:
    """Load what `policy_weights` saved; every saved name must exist with its shape."""
    sd = policy.state_dict()
    unknown = [k for k in weights if k not in sd]
    bad = [k for k in weights if k in sd and tuple(sd[k].shape) != tuple(weights[k].shape)]
    if unknown or bad:
        raise ValueError(
            f"policy weights do not fit this {policy.backbone.info.name} policy: unknown {unknown[:10]}, "
            f"wrong shape {bad[:10]}; rebuild it from the same PolicySpec"
        )
    policy.load_state_dict(weights, strict=False)


@torch.no_grad()
def predict_loader(policy: Policy, loader, device: str | torch.device = "cpu") -> dict[str, Any]:
    """Predictions over a DataLoader of `data.PolicyFrames` batches.

    Returns:
        {"pred": (N, 9), "label": (N, 9) numpy float64, "clip_id": [N], "frame": (N,) int64}.
    """
    policy.train(False)
    preds, labels, clips, frames = [], [], [], []
    for b in loader:
        x = {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in b.items()}
        preds.append(policy(x["frames"], x.get("proprio"), x.get("location")).float().cpu().numpy())
        labels.append(b["label"].numpy())
        clips += list(b["clip_id"])
        frames.append(torch.as_tensor(b["frame"]).numpy())
    return {
        "pred": _stack(preds, 9),
        "label": _stack(labels, 9),
        "clip_id": clips,
        "frame": np.concatenate(frames).astype(np.int64) if frames else np.zeros(0, np.int64),
    }


def _stack(parts: list[np.ndarray], width: int) -> np.ndarray:
    return np.concatenate(parts).astype(np.float64) if parts else np.zeros((0, width))
