"""Fixtures for the policy tests: the official V-JEPA checkpoint layout, written from its description.

The layout is built from REFERENCE.md (V-JEPA section) and the pre-training script's
`save_checkpoint` (top-level keys encoder, predictor, target_encoder, opt, scaler, epoch, loss,
batch_size, world_size, lr), never from our modules, so a renamed parameter fails the tests.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch

from embodiswap.models.policy.vjepa import VJEPAConfig, sincos_3d

PREFIX = "module.backbone."  # DistributedDataParallel("module.") around the multi-mask wrapper ("backbone.")


def _block_shapes(prefix: str, d: int) -> dict[str, tuple[int, ...]]:
    return {
        f"{prefix}.norm1.weight": (d,), f"{prefix}.norm1.bias": (d,),
        f"{prefix}.attn.qkv.weight": (3 * d, d), f"{prefix}.attn.qkv.bias": (3 * d,),
        f"{prefix}.attn.proj.weight": (d, d), f"{prefix}.attn.proj.bias": (d,),
        f"{prefix}.norm2.weight": (d,), f"{prefix}.norm2.bias": (d,),
        f"{prefix}.mlp.fc1.weight": (4 * d, d), f"{prefix}.mlp.fc1.bias": (4 * d,),
        f"{prefix}.mlp.fc2.weight": (d, 4 * d), f"{prefix}.mlp.fc2.bias": (d,),
    }  # fmt: skip


def official_encoder_shapes(c: VJEPAConfig) -> dict[str, tuple[int, ...]]:
    """Names and shapes of a released encoder state dict (prefix stripped)."""
    d, n = c.embed_dim, c.num_patches
    out = {
        "pos_embed": (1, n, d),
        "patch_embed.proj.weight": (d, 3, c.tubelet_size, c.patch_size, c.patch_size),
        "patch_embed.proj.bias": (d,),
    }
    for i in range(c.depth):
        out.update(_block_shapes(f"blocks.{i}", d))
    out.update({"norm.weight": (d,), "norm.bias": (d,)})
    return out


def official_predictor_shapes(c: VJEPAConfig) -> dict[str, tuple[int, ...]]:
    """Names and shapes of a released predictor state dict (prefix stripped)."""
    d, p, n = c.embed_dim, c.pred_embed_dim, c.num_patches
    out = {
        "predictor_embed.weight": (p, d), "predictor_embed.bias": (p,),
        "mask_tokens.0": (1, 1, p), "mask_tokens.1": (1, 1, p),
        "predictor_pos_embed": (1, n, p),
    }  # fmt: skip
    for i in range(c.pred_depth):
        out.update(_block_shapes(f"predictor_blocks.{i}", p))
    out.update({
        "predictor_norm.weight": (p,), "predictor_norm.bias": (p,),
        "predictor_proj.weight": (d, p), "predictor_proj.bias": (d,),
    })  # fmt: skip
    return out


def random_state(shapes: dict[str, tuple[int, ...]], gen: torch.Generator, c: VJEPAConfig, init: str) -> dict[str, torch.Tensor]:
    """Random tensors by name. "randn": N(0, 1) everywhere (bit-for-bit checks). "trained-like":
    the fixed sin-cos tables, unit norms, weights of std 1/sqrt(fan_in) and N(0, 1) mask tokens, so
    signals pass through the network the way they do through trained weights."""
    out = {}
    for name, shape in shapes.items():
        if init == "randn":
            t = torch.randn(shape, generator=gen)
        elif name in ("pos_embed", "predictor_pos_embed"):
            t = torch.from_numpy(sincos_3d(shape[-1], c.grid_size, c.grid_depth)).float().unsqueeze(0)
        elif name.startswith("mask_tokens"):
            t = torch.randn(shape, generator=gen)
        elif len(shape) >= 2:
            t = torch.randn(shape, generator=gen) / math.sqrt(math.prod(shape[1:]))
        elif name.endswith("weight"):
            t = torch.ones(shape)
        else:
            t = torch.zeros(shape)
        out[PREFIX + name] = t
    return out


def write_official_fake(path, c: VJEPAConfig, seed: int = 0, init: str = "randn") -> dict:
    """A checkpoint with every top-level key of the released file, random tensors of the real names."""
    gen = torch.Generator().manual_seed(seed)
    enc_shapes, pred_shapes = official_encoder_shapes(c), official_predictor_shapes(c)
    data = {
        "encoder": random_state(enc_shapes, gen, c, init),
        "predictor": random_state(pred_shapes, gen, c, init),
        "target_encoder": random_state(enc_shapes, gen, c, init),
        "opt": {"state": {0: {"step": torch.tensor(10.0), "exp_avg": torch.zeros(3)}}, "param_groups": [{"lr": 1e-4, "params": [0]}]},
        "scaler": {"scale": 65536.0, "growth_factor": 2.0, "backoff_factor": 0.5, "growth_interval": 2000, "_growth_tracker": 0},
        "epoch": 300,
        "loss": 0.123,
        "batch_size": 24,
        "world_size": 128,
        "lr": 0.000625,
    }
    torch.save(data, path)
    return data



@pytest.fixture(scope="session")
def vjepa_layout() -> SimpleNamespace:
    """The official layout: `PREFIX`, `encoder_shapes(config)`, `predictor_shapes(config)`, `write(path, config, seed, init)`."""
    return SimpleNamespace(
        PREFIX=PREFIX,
        encoder_shapes=official_encoder_shapes,
        predictor_shapes=official_predictor_shapes,
        write=write_official_fake,
    )
