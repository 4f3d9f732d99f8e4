"""The attention probe: backbone tokens + proprioception + action location -> the 9-number label.

PAPER.md section 7: the predictor's tokens, a proprioception token (the current 4x4 gripper pose
through a linear layer) and a location token (the action's 3D point through a linear layer) are
concatenated; learned queries read them through two cross-attention layers, then two self-attention
layers run over the queries together with the proprioception and location tokens, and a linear head
on the mean query gives translation (3) + 6D rotation (6). (The paper does not say over what its
self-attention runs; see `AttentionProbe.forward` for why the two extra tokens join it.)

Per action (PAPER.md section 6) each extra input is used, replaced by a learned placeholder token
(the network sees that the input is absent, and nothing leaks from it), or, for the location,
"noisy": the paper feeds a noisy location estimate for pour. The dataset's pour location already is
such an estimate (the labels step adds seeded noise, `labels.location_noise_m`), and that is what
evaluation and deployment feed; in training the probe adds fresh noise on top at every step, so the
policy learns to tolerate an estimate instead of memorising one fixed noise draw.
"""

from __future__ import annotations

from enum import Enum
from typing import Literal

import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field
from torch import nn

from embodiswap.robots.geometry import IDENTITY_6D
from embodiswap.models.policy.vjepa import Block


class InputMode(str, Enum):
    """How an extra input (proprioception, location) reaches the probe."""

    USE = "use"
    PLACEHOLDER = "placeholder"
    NOISY = "noisy"
    START = "start"
    """Location only: the point where the action began (the gripper's position at the clip's
    first labelled frame, `labels/start`; in a closed loop, where the episode started) in place
    of the action location. Not the paper's (a placeholder for open, close and cut): with the
    current gripper pose it tells the probe how far the motion has come, which one frame of a
    random-weight encoder does not (README, "Zero-shot results")."""


class ActionInputs(BaseModel):
    """Which extra inputs one action feeds the probe.

    Attributes:
        proprio: "use" the current gripper pose, or a "placeholder".
        location: "use" the action location, a "placeholder", a "noisy" one, or the action's
            "start" point (`InputMode.START`).
        location_noise_m: standard deviation of the noise added to each location coordinate in
            training, metres (only with location = "noisy").
        location_frame: the frame the location token is given in: "camera" (as the dataset stores
            it, the paper's l_0) or "gripper" (the same point in the current gripper frame,
            inv(p_0) @ l_0, computed from the proprioception even when its own token is a
            placeholder). The label's translation is in the current gripper frame, so a target in
            that frame maps almost linearly onto it; from the camera frame the probe has to learn
            the rotation by the gripper pose itself.
        location_unit_m: the location token reads the point in units of this many metres (0.1:
            decimetres). The linear layer's default initialisation gives its bias about 0.6 and
            each weight about 0.6, so a point of 0.2 m moves the token by a fifth of its bias and
            the probe is slow to see it; in decimetres the point's own variation leads.
    """

    model_config = ConfigDict(frozen=True)

    proprio: InputMode = Field(InputMode.USE, description="'use' the gripper pose or a 'placeholder'")
    location: InputMode = Field(InputMode.USE, description="'use', 'placeholder', 'noisy' or 'start' location")
    location_noise_m: float = Field(0.02, ge=0.0, description="training noise on the location, std in metres (noisy mode)")
    location_frame: Literal["camera", "gripper"] = Field("camera", description="location token in the camera frame or the current gripper frame")
    location_unit_m: float = Field(1.0, gt=0.0, description="the location token reads the point in units of this many metres")

    def model_post_init(self, __context) -> None:
        if self.proprio in (InputMode.NOISY, InputMode.START):
            raise ValueError(f"proprio can be 'use' or 'placeholder', not {self.proprio.value!r}")


# PAPER.md section 6: the location is a placeholder for open, close and cut and a noisy estimate
# for pour; proprioception is used for every action but place. The noise level for pour is not in
# the paper: 2 cm, the labels step's default, is our choice, a setting.
ACTION_INPUTS: dict[str, ActionInputs] = {
    "open": ActionInputs(proprio="use", location="placeholder"),
    "close": ActionInputs(proprio="use", location="placeholder"),
    "cut": ActionInputs(proprio="use", location="placeholder"),
    "pour": ActionInputs(proprio="use", location="noisy", location_noise_m=0.02),
    "place": ActionInputs(proprio="placeholder", location="use"),
}
# The backbone comparison (Table I) trains the probe without proprioception or location.
NO_EXTRA_INPUTS = ActionInputs(proprio="placeholder", location="placeholder")


def action_inputs(action: str) -> ActionInputs:
    """The paper's input table entry for an action (open, close, pour, cut, place)."""
    if action not in ACTION_INPUTS:
        raise KeyError(f"unknown action {action!r}; known: {', '.join(ACTION_INPUTS)}")
    return ACTION_INPUTS[action]


class ProbeSettings(BaseModel):
    """Size of the attention probe.

    Attributes:
        dim: probe width; backbone tokens are projected to it.
        num_heads: attention heads.
        num_queries: learned queries; the head reads their mean.
        cross_layers: cross-attention layers (queries attend to the tokens).
        self_layers: self-attention layers over the queries and the proprio and location tokens.
        mlp_ratio: MLP hidden width over `dim`.
        proprio_numbers: 12 (the top three rows of the 4x4 pose) or 16 (all of it).
    """

    model_config = ConfigDict(frozen=True)

    dim: int = Field(384, description="probe width; backbone tokens are projected to it")
    num_heads: int = Field(8, description="attention heads")
    num_queries: int = Field(4, description="learned queries; the head reads their mean")
    cross_layers: int = Field(2, description="cross-attention layers")
    self_layers: int = Field(2, description="self-attention layers over the queries and the 2 extra tokens")
    mlp_ratio: float = Field(4.0, description="MLP hidden width over dim")
    proprio_numbers: int = Field(12, description="12 (top 3 rows of the pose) or 16 numbers")

    def model_post_init(self, __context) -> None:
        if self.proprio_numbers not in (12, 16):
            raise ValueError(f"proprio_numbers must be 12 or 16, got {self.proprio_numbers}")
        if self.dim % self.num_heads:
            raise ValueError(f"probe dim {self.dim} is not divisible by {self.num_heads} heads")


class CrossAttentionBlock(nn.Module):
    """Queries attend to a token sequence (pre-norm), then an MLP on the queries."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float):
        super().__init__()
        self.norm_q = nn.LayerNorm(dim, eps=1e-6)
        self.norm_kv = nn.LayerNorm(dim, eps=1e-6)
        self.attn = nn.MultiheadAttention(dim, num_heads, batch_first=True)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(dim, int(dim * mlp_ratio)), nn.GELU(), nn.Linear(int(dim * mlp_ratio), dim))

    def forward(self, q: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        kv = self.norm_kv(tokens)
        q = q + self.attn(self.norm_q(q), kv, kv, need_weights=False)[0]
        return q + self.mlp(self.norm2(q))


class AttentionProbe(nn.Module):
    """Learned-query attention probe over backbone tokens plus the proprio and location tokens."""

    def __init__(self, token_dim: int, settings: ProbeSettings | None = None):
        """
        Args:
            token_dim: width D of the backbone's tokens.
            settings: probe size.
        """
        super().__init__()
        s = settings or ProbeSettings()
        self.settings = s
        # The input projection: any backbone's width to the probe's.
        self.token_proj = nn.Linear(token_dim, s.dim)
        self.proprio_proj = nn.Linear(s.proprio_numbers, s.dim)
        self.location_proj = nn.Linear(3, s.dim)
        self.proprio_placeholder = nn.Parameter(torch.zeros(1, 1, s.dim))
        self.location_placeholder = nn.Parameter(torch.zeros(1, 1, s.dim))
        # Type embeddings tell the probe which token is which: the attention itself is order-free.
        self.type_embed = nn.Parameter(torch.zeros(3, s.dim))
        self.queries = nn.Parameter(torch.zeros(1, s.num_queries, s.dim))
        self.cross = nn.ModuleList(CrossAttentionBlock(s.dim, s.num_heads, s.mlp_ratio) for _ in range(s.cross_layers))
        self.self_attn = nn.ModuleList(Block(s.dim, s.num_heads, s.mlp_ratio) for _ in range(s.self_layers))
        self.norm = nn.LayerNorm(s.dim, eps=1e-6)
        self.head = nn.Linear(s.dim, 9)
        for p in (self.proprio_placeholder, self.location_placeholder, self.type_embed, self.queries):
            nn.init.trunc_normal_(p, std=0.02)
        # Start from "no motion" (translation 0, the identity's 6D): with AdamW at lr 1e-3 a bias
        # moves about 1e-3 a step, so reaching the 6D's ones from zero would take the first
        # thousand steps; small head weights keep the start close to it.
        nn.init.trunc_normal_(self.head.weight, std=0.02)
        with torch.no_grad():
            self.head.bias.copy_(torch.tensor((0.0, 0.0, 0.0) + IDENTITY_6D))
        # The head's output in label units is target_mean + target_scale * head(...): the identity
        # map unless `set_target_stats` standardises the labels (saved with the weights; files
        # written before these buffers existed load with the identity).
        self.register_buffer("target_mean", torch.zeros(9))
        self.register_buffer("target_scale", torch.ones(9))

    @torch.no_grad()
    def set_target_stats(self, mean: torch.Tensor, scale: torch.Tensor) -> None:
        """Predict labels standardised by a per-number mean and scale (from the training labels);
        call it before training.

        The head's bias is moved so that the untrained probe still starts from no motion, and the
        loss (`scaled_l1`) weighs each number by 1 / scale: translations of a few centimetres then
        count as much as the rotation's 6D instead of a tenth of it.
        """
        dev = self.target_mean.device
        mean, scale = (torch.as_tensor(v, dtype=torch.float32).to(dev) for v in (mean, scale))
        if mean.shape != (9,) or scale.shape != (9,) or not bool((scale > 0).all()):
            raise ValueError(f"target stats must be (9,) with a positive scale, got {tuple(mean.shape)} / {tuple(scale.shape)}")
        start = self.target_mean + self.target_scale * self.head.bias  # the output at a zero feature
        # the head's small weights stay as they are, now in standardised units: its start stays
        # close to no motion by the same small margin relative to each number's spread
        self.head.bias.copy_((start - mean) / scale)
        self.target_mean.copy_(mean)
        self.target_scale.copy_(scale)

    def forward(
        self,
        tokens: torch.Tensor,
        proprio: torch.Tensor | None = None,
        location: torch.Tensor | None = None,
        inputs: ActionInputs = ActionInputs(),
    ) -> torch.Tensor:
        """Predict the label.

        Args:
            tokens: (B, N, token_dim) backbone tokens.
            proprio: (B, 4, 4) current gripper pose in the camera frame (metres); may be None when
                `inputs.proprio` is "placeholder" and the location is not taken in the gripper frame.
            location: (B, 3) action location in the camera frame (metres); may be None when
                `inputs.location` is "placeholder".
            inputs: the action's input modes.

        Returns:
            (B, 9): translation (metres) then the 6D rotation, raw (not re-orthonormalised).
        """
        b = tokens.shape[0]
        x = self.token_proj(tokens) + self.type_embed[0]  # (B, N, dim)
        p = self._proprio_token(proprio, inputs, b, x) + self.type_embed[1]  # (B, 1, dim)
        loc = self._location_token(location, inputs, b, x, proprio) + self.type_embed[2]  # (B, 1, dim)
        extra = torch.cat([p, loc], dim=1)  # (B, 2, dim)
        q = self.queries.expand(b, -1, -1)  # (B, Q, dim)
        kv = torch.cat([x, extra], dim=1)  # (B, N + 2, dim)
        for blk in self.cross:
            q = blk(q, kv)
        # The self-attention runs over the queries and the two extra tokens too: among 1372 visual
        # tokens those two get about 1/1374 of the cross-attention at the start, and so almost no
        # gradient; here each is one of the Q + 2 tokens every query attends to.
        n_q = q.shape[1]
        q = torch.cat([q, extra], dim=1)  # (B, Q + 2, dim)
        for blk in self.self_attn:
            q = blk(q)
        z = self.head(self.norm(q[:, :n_q]).mean(dim=1))  # (B, 9)
        return self.target_mean.to(z.dtype) + self.target_scale.to(z.dtype) * z

    def _proprio_token(self, proprio, inputs: ActionInputs, b: int, like: torch.Tensor) -> torch.Tensor:
        if inputs.proprio is InputMode.PLACEHOLDER:
            return self.proprio_placeholder.expand(b, -1, -1).to(like.dtype)
        if proprio is None:
            raise ValueError("the probe is set to use proprioception but got none (pass proprio (B, 4, 4))")
        flat = proprio.reshape(b, 16)[:, : self.settings.proprio_numbers].to(like.dtype)
        return self.proprio_proj(flat).unsqueeze(1)

    def _location_token(self, location, inputs: ActionInputs, b: int, like: torch.Tensor, proprio=None) -> torch.Tensor:
        if inputs.location is InputMode.PLACEHOLDER:
            return self.location_placeholder.expand(b, -1, -1).to(like.dtype)
        if location is None:
            raise ValueError(f"the probe is set to location={inputs.location.value!r} but got none (pass location (B, 3))")
        location = location.to(like.dtype)
        if inputs.location is InputMode.NOISY and self.training:
            location = location + inputs.location_noise_m * torch.randn_like(location)
        if inputs.location_frame == "gripper":
            if proprio is None:
                raise ValueError("the probe takes the location in the gripper frame but got no proprioception (pass proprio (B, 4, 4))")
            T = proprio.to(like.dtype)
            # inv(T) @ l for a rigid T: R^T (l - t), batched: (B, 3)
            location = torch.einsum("bji,bj->bi", T[:, :3, :3], location - T[:, :3, 3])
        if inputs.location_unit_m != 1.0:
            location = location / inputs.location_unit_m
        return self.location_proj(location).unsqueeze(1)


def target_stats(labels, min_scale: float = 0.01) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-number mean and scale of training labels (N, 9) for `AttentionProbe.set_target_stats`.

    The scale is the standard deviation, floored at `min_scale` (metres for the translation, 6D
    units for the rotation): a number that never moves (cut's rotation) is not blown up into noise.
    """
    y = torch.as_tensor(labels, dtype=torch.float64).reshape(-1, 9)
    if y.shape[0] == 0:
        raise ValueError("no training labels to standardise")
    return y.mean(0).float(), y.std(0, unbiased=False).clamp_min(min_scale).float()


def scaled_l1(pred: torch.Tensor, target: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """L1 with each of the 9 numbers divided by its scale (the plain L1 for a scale of ones)."""
    scale = scale.to(pred.device, pred.dtype)
    return F.l1_loss(pred / scale, target.to(pred.dtype) / scale)


def l1_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The training loss: mean absolute error over the 9 numbers, (B, 9) x2 -> scalar."""
    return F.l1_loss(pred, target)
