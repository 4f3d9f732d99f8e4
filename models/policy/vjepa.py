"""The V-JEPA video encoder and predictor (Bardes et al. 2024), written from the paper's description.

Parameter and buffer names follow the released checkpoints (`vitl16.pth.tar`, `vith16.pth.tar`)
once their `module.backbone.` prefix is stripped, so `load_state_dict` takes them as they are
(see `checkpoint.py`). Nothing here downloads or opens a file.

Tokens are ordered (tubelet, row, column): a clip (B, C, T, H, W) of T frames at H = W = img_size
gives (T / tubelet_size) * (img_size / patch_size)^2 tokens. The position tables are fixed 3D
sin-cos tables for the configured `num_frames`; a shorter clip takes the leading rows of the table
(its first tubelets) and is never resampled, because resampling a 16-frame table to 2 frames
would move every token to a time the model never saw.

One frame in (PAPER.md section 7): the frame fills the first tubelet (repeated over its two frames),
the encoder sees only those tokens (the context), and the predictor gets mask tokens at the
positions of the future tubelets (the targets). See `single_frame_indices` and `frame_to_tubelet`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

# V-JEPA normalises pixels with the ImageNet statistics (RGB, values in [0, 1] before).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class VJEPAConfig:
    """The size of a V-JEPA encoder and predictor.

    Attributes:
        name: the registry name, e.g. "vjepa-l".
        img_size: input height and width in pixels (square; the released models use 224).
        patch_size: spatial patch side in pixels.
        num_frames: frames per clip the position tables were made for (16 in the released models).
        tubelet_size: frames per tubelet (temporal patch).
        in_chans: input channels (RGB).
        embed_dim: encoder width D.
        depth: encoder blocks.
        num_heads: encoder attention heads.
        mlp_ratio: hidden width of each MLP over the block width.
        pred_embed_dim: predictor width Dp.
        pred_depth: predictor blocks.
        pred_num_heads: predictor heads (the released predictors use the encoder's head count).
        num_mask_tokens: learned mask tokens (one per masking strategy in pre-training: 2).
        uniform_power: split the sin-cos channels equally over time, rows and columns, as released.
    """

    name: str
    img_size: int = 224
    patch_size: int = 16
    num_frames: int = 16
    tubelet_size: int = 2
    in_chans: int = 3
    embed_dim: int = 1024
    depth: int = 24
    num_heads: int = 16
    mlp_ratio: float = 4.0
    pred_embed_dim: int = 384
    pred_depth: int = 12
    pred_num_heads: int = 16
    num_mask_tokens: int = 2
    uniform_power: bool = True

    @property
    def grid_size(self) -> int:
        """Patches along one image side."""
        return self.img_size // self.patch_size

    @property
    def grid_depth(self) -> int:
        """Tubelets along time for `num_frames` frames."""
        return self.num_frames // self.tubelet_size

    @property
    def tokens_per_tubelet(self) -> int:
        """Tokens of one tubelet: grid_size squared (196 at 224 px, patch 16)."""
        return self.grid_size**2

    @property
    def num_patches(self) -> int:
        """Rows of the position tables: all tokens of a `num_frames` clip (1568 released)."""
        return self.grid_depth * self.tokens_per_tubelet


CONFIGS: dict[str, VJEPAConfig] = {
    # CPU tests and demos: the released code path (16 frames, tubelet 2, patch 16, 3D sin-cos,
    # 2 mask tokens) at 64 px so one tubelet is 16 tokens and the targets 112.
    "vjepa-tiny": VJEPAConfig(
        name="vjepa-tiny", img_size=64, embed_dim=192, depth=2, num_heads=3,
        pred_embed_dim=96, pred_depth=2, pred_num_heads=3,
    ),
    "vjepa-l": VJEPAConfig(name="vjepa-l", embed_dim=1024, depth=24, num_heads=16, pred_num_heads=16),
    "vjepa-h": VJEPAConfig(name="vjepa-h", embed_dim=1280, depth=32, num_heads=16, pred_num_heads=16),
    "vjepa-h-384": VJEPAConfig(
        name="vjepa-h-384", img_size=384, embed_dim=1280, depth=32, num_heads=16, pred_num_heads=16
    ),
}  # fmt: skip


def vjepa_config(name: str) -> VJEPAConfig:
    """The configuration registered as `name` ("vjepa-tiny", "vjepa-l", "vjepa-h", "vjepa-h-384")."""
    if name not in CONFIGS:
        raise KeyError(f"unknown V-JEPA size {name!r}; known: {', '.join(sorted(CONFIGS))}")
    return CONFIGS[name]


# --------------------------------------------------------------------------- position tables


def sincos_1d(dim: int, positions: np.ndarray) -> np.ndarray:
    """Sin-cos features of positions: (M,) -> (M, dim), sines then cosines, periods up to 10000."""
    if dim % 2:
        raise ValueError(f"sin-cos width must be even, got {dim}")
    freqs = 1.0 / 10000 ** (np.arange(dim // 2, dtype=np.float64) / (dim / 2.0))  # (dim/2,)
    angles = positions.reshape(-1, 1).astype(np.float64) * freqs[None, :]  # (M, dim/2)
    return np.concatenate([np.sin(angles), np.cos(angles)], axis=1)


def sincos_3d(dim: int, grid_size: int, grid_depth: int, uniform_power: bool = True) -> np.ndarray:
    """The fixed 3D position table, rows in (time, row, column) order: (grid_depth * grid_size^2, dim).

    Channels are [time | row | column]. With `uniform_power` each axis gets the same even number of
    channels, ceil(dim / 6) * 2, and the table is cut to `dim`; otherwise time gets half and rows and
    columns a quarter each.
    """
    t, h, w = np.meshgrid(
        np.arange(grid_depth), np.arange(grid_size), np.arange(grid_size), indexing="ij"
    )  # each (grid_depth, grid_size, grid_size)
    if uniform_power:
        dt = dh = dw = int(math.ceil(dim / 6) * 2)
    else:
        dt, dh, dw = dim // 2, dim // 4, dim // 4
    table = np.concatenate([sincos_1d(dt, t), sincos_1d(dh, h), sincos_1d(dw, w)], axis=1)
    return table[:, :dim]


# --------------------------------------------------------------------------- building blocks


class PatchEmbed3D(nn.Module):
    """Tubelet embedding: a Conv3d with kernel = stride = (tubelet, patch, patch)."""

    def __init__(self, patch_size: int, tubelet_size: int, in_chans: int, embed_dim: int):
        super().__init__()
        self.proj = nn.Conv3d(
            in_chans,
            embed_dim,
            kernel_size=(tubelet_size, patch_size, patch_size),
            stride=(tubelet_size, patch_size, patch_size),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, T, H, W) -> (B, N, D) tokens in (tubelet, row, column) order."""
        return self.proj(x).flatten(2).transpose(1, 2)


class MLP(nn.Module):
    """Two linear layers with a GELU between (names `fc1`, `fc2` as released)."""

    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Attention(nn.Module):
    """Multi-head self-attention with one fused `qkv` projection and an output `proj`."""

    def __init__(self, dim: int, num_heads: int):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"width {dim} is not divisible by {num_heads} heads")
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # (b, heads, n, d/heads)
        return self.proj(y.transpose(1, 2).reshape(b, n, d))


class Block(nn.Module):
    """A pre-norm transformer block: x + attn(norm1(x)), then x + mlp(norm2(x))."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = MLP(dim, int(dim * mlp_ratio))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


def _init_weights(module: nn.Module, blocks: nn.ModuleList, std: float = 0.02) -> None:
    """Truncated-normal weights, zero biases, unit norms; deeper residual outputs scaled down."""
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv3d)):
            nn.init.trunc_normal_(m.weight, std=std, a=-2 * std, b=2 * std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
    # Each block adds to the residual stream; dividing its output layers by sqrt(2 * layer)
    # keeps the stream's variance from growing with depth at initialisation.
    with torch.no_grad():
        for layer, blk in enumerate(blocks, start=1):
            blk.attn.proj.weight.div_(math.sqrt(2.0 * layer))
            blk.mlp.fc2.weight.div_(math.sqrt(2.0 * layer))


def fan_in_init(module: nn.Module, generator: torch.Generator | None = None) -> None:
    """Re-draw a module's random weights the way trained weights scale, for runs without a checkpoint.

    Weight matrices and kernels get std 1 / sqrt(fan_in), norms weight 1 and bias 0, other biases 0,
    mask tokens N(0, 1); fixed position tables are kept. With the pre-training initialisation
    (std 0.02, zero mask tokens) an untrained predictor's output hardly depends on the frame
    (measured at vjepa-tiny: its spread across frames is about 1/350 of its spread across tokens),
    so a random-weight policy learns from the pixels only very slowly; with this one it is about half.
    """
    with torch.no_grad():
        for name, p in module.named_parameters():
            if "mask_tokens" in name:
                p.normal_(generator=generator)
            elif p.dim() >= 2:
                p.normal_(generator=generator).div_(math.sqrt(p[0].numel()))
            elif name.endswith("weight") and "norm" in name:
                p.fill_(1.0)
            else:
                p.zero_()


def gather_tokens(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Pick tokens by index: x (B, N, D), index (K,) or (B, K) -> (B, K, D)."""
    if index.dim() == 1:
        index = index.unsqueeze(0).expand(x.shape[0], -1)
    return torch.gather(x, 1, index.unsqueeze(-1).expand(-1, -1, x.shape[-1]))


# --------------------------------------------------------------------------- encoder and predictor


class VJEPAEncoder(nn.Module):
    """The V-JEPA ViT encoder.

    State-dict names: `pos_embed` (1, num_patches, D), `patch_embed.proj.{weight,bias}`,
    `blocks.{i}.{norm1,attn.qkv,attn.proj,norm2,mlp.fc1,mlp.fc2}.{weight,bias}`, `norm.{weight,bias}`.
    """

    def __init__(self, config: VJEPAConfig):
        super().__init__()
        self.config = config
        c = config
        self.patch_embed = PatchEmbed3D(c.patch_size, c.tubelet_size, c.in_chans, c.embed_dim)
        table = sincos_3d(c.embed_dim, c.grid_size, c.grid_depth, c.uniform_power)
        # A buffer, not a parameter: the table is fixed, yet the released files store it, so it
        # must be in the state dict under the same name.
        self.register_buffer("pos_embed", torch.from_numpy(table).float().unsqueeze(0), persistent=True)
        self.blocks = nn.ModuleList(Block(c.embed_dim, c.num_heads, c.mlp_ratio) for _ in range(c.depth))
        self.norm = nn.LayerNorm(c.embed_dim, eps=1e-6)
        _init_weights(self, self.blocks)

    def forward(self, clip: torch.Tensor, keep: torch.Tensor | None = None) -> torch.Tensor:
        """Encode a clip, attending only among the kept tokens.

        Args:
            clip: (B, C, T, H, W) normalised pixels; T a multiple of `tubelet_size` and at most
                `num_frames`; H = W = `img_size`.
            keep: token indices to keep, (K,) or (B, K), into the clip's (T / tubelet) * grid^2
                tokens; None keeps all. Dropped tokens never enter attention.

        Returns:
            (B, K, D) encoded tokens, in the order of `keep`.
        """
        c = self.config
        _, _, t, h, w = clip.shape
        if h != c.img_size or w != c.img_size:
            raise ValueError(
                f"{c.name} encoder: input is {h}x{w} px but its position table is for "
                f"{c.img_size}x{c.img_size}; resize the frames to {c.img_size} (see augment.py)"
            )
        if t % c.tubelet_size or t > c.num_frames or t == 0:
            raise ValueError(
                f"{c.name} encoder: {t} frames in, expected a multiple of {c.tubelet_size} up to "
                f"{c.num_frames}; feed one frame through frame_to_tubelet"
            )
        x = self.patch_embed(clip)  # (B, N_in, D)
        x = x + self.pos_embed[:, : x.shape[1]].to(x.dtype)  # leading rows: the first tubelets
        if keep is not None:
            x = gather_tokens(x, keep)  # (B, K, D)
        for blk in self.blocks:
            x = blk(x)
        return self.norm(x)


class VJEPAPredictor(nn.Module):
    """The V-JEPA predictor: context tokens plus positional mask tokens -> target tokens.

    State-dict names: `predictor_embed`, `mask_tokens.{0,1}` (1, 1, Dp), `predictor_pos_embed`
    (1, num_patches, Dp), `predictor_blocks.{i}...`, `predictor_norm`, `predictor_proj`.
    """

    def __init__(self, config: VJEPAConfig):
        super().__init__()
        self.config = config
        c = config
        self.predictor_embed = nn.Linear(c.embed_dim, c.pred_embed_dim)
        self.mask_tokens = nn.ParameterList(
            nn.Parameter(torch.zeros(1, 1, c.pred_embed_dim)) for _ in range(c.num_mask_tokens)
        )
        table = sincos_3d(c.pred_embed_dim, c.grid_size, c.grid_depth, c.uniform_power)
        self.register_buffer(
            "predictor_pos_embed", torch.from_numpy(table).float().unsqueeze(0), persistent=True
        )
        self.predictor_blocks = nn.ModuleList(
            Block(c.pred_embed_dim, c.pred_num_heads, c.mlp_ratio) for _ in range(c.pred_depth)
        )
        self.predictor_norm = nn.LayerNorm(c.pred_embed_dim, eps=1e-6)
        self.predictor_proj = nn.Linear(c.pred_embed_dim, c.embed_dim)
        _init_weights(self, self.predictor_blocks)  # mask tokens stay zero, as released

    def forward(
        self,
        context: torch.Tensor,
        context_index: torch.Tensor,
        target_index: torch.Tensor,
        mask_index: int = 1,
    ) -> torch.Tensor:
        """Predict the encoder features at the target positions.

        Args:
            context: (B, Nc, D) encoder tokens of the context.
            context_index: (Nc,) or (B, Nc) positions of the context tokens in the full
                `num_frames` clip (rows of the position table).
            target_index: (Nt,) or (B, Nt) positions to predict.
            mask_index: which learned mask token to use (taken modulo `num_mask_tokens`).

        Returns:
            (B, Nt, D) predicted target tokens in encoder width.
        """
        b, n_ctx, _ = context.shape
        pos = self.predictor_pos_embed.expand(b, -1, -1).to(context.dtype)  # (B, num_patches, Dp)
        x = self.predictor_embed(context) + gather_tokens(pos, context_index)  # (B, Nc, Dp)
        token = self.mask_tokens[mask_index % len(self.mask_tokens)].to(context.dtype)  # (1, 1, Dp)
        tgt_pos = gather_tokens(pos, target_index)  # (B, Nt, Dp)
        x = torch.cat([x, token.expand_as(tgt_pos) + tgt_pos], dim=1)  # (B, Nc + Nt, Dp)
        for blk in self.predictor_blocks:
            x = blk(x)
        x = self.predictor_norm(x)
        return self.predictor_proj(x[:, n_ctx:])  # (B, Nt, D)


# --------------------------------------------------------------------------- one frame in


def frame_to_tubelet(frames: torch.Tensor, tubelet_size: int = 2) -> torch.Tensor:
    """One frame as the first tubelet: (B, C, H, W) -> (B, C, tubelet_size, H, W), repeated in time.

    V-JEPA's own image evaluation repeats an image over the clip; with the encoder keeping only the
    first tubelet's tokens, this 2-frame clip gives exactly the features of that repeated clip.
    """
    return frames.unsqueeze(2).expand(-1, -1, tubelet_size, -1, -1)


def single_frame_indices(config: VJEPAConfig, num_future_tubelets: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Context and target token positions for one frame in.

    Args:
        config: the model size.
        num_future_tubelets: future tubelets to predict, 1 to grid_depth - 1 (None: all, 7 for a
            16-frame model). Their rows of the 16-frame position table are used as they are.

    Returns:
        (context_index (Nc,), target_index (Nt,)) as int64; Nc = grid^2 (the first tubelet),
        Nt = num_future_tubelets * grid^2 (1372 for the released models with all 7).
    """
    n = config.tokens_per_tubelet
    future = config.grid_depth - 1 if num_future_tubelets is None else num_future_tubelets
    if not 1 <= future <= config.grid_depth - 1:
        raise ValueError(
            f"{config.name}: num_future_tubelets must be 1..{config.grid_depth - 1}, got {future}"
        )
    return torch.arange(n), torch.arange(n, n * (1 + future))


def normalize_frames(frames: torch.Tensor) -> torch.Tensor:
    """RGB in [0, 1], channels on dim 1 -> ImageNet-normalised (any shape (B, 3, ...))."""
    shape = (1, 3) + (1,) * (frames.dim() - 2)
    mean = torch.tensor(IMAGENET_MEAN, dtype=frames.dtype, device=frames.device).view(shape)
    std = torch.tensor(IMAGENET_STD, dtype=frames.dtype, device=frames.device).view(shape)
    return (frames - mean) / std
