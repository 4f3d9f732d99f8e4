"""The official V-JEPA checkpoint layout loads bit for bit; any difference is reported by name.

The fake file is built from the layout as documented (REFERENCE.md, V-JEPA section, and the
pre-training script's `save_checkpoint`), not from our modules, so a renamed parameter fails here.
"""

from __future__ import annotations

import pytest
import torch

from embodiswap.models.policy.checkpoint import CheckpointMismatchError, load_vjepa_checkpoint
from embodiswap.models.policy.vjepa import VJEPAConfig, VJEPAEncoder, VJEPAPredictor, vjepa_config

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


def random_state(shapes: dict[str, tuple[int, ...]], gen: torch.Generator) -> dict[str, torch.Tensor]:
    return {PREFIX + name: torch.randn(shape, generator=gen) for name, shape in shapes.items()}


def write_official_fake(path, c: VJEPAConfig, seed: int = 0) -> dict:
    """A checkpoint with every top-level key of the released file, random tensors of the real names."""
    gen = torch.Generator().manual_seed(seed)
    enc_shapes, pred_shapes = official_encoder_shapes(c), official_predictor_shapes(c)
    data = {
        "encoder": random_state(enc_shapes, gen),
        "predictor": random_state(pred_shapes, gen),
        "target_encoder": random_state(enc_shapes, gen),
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


@pytest.fixture(scope="module")
def tiny() -> VJEPAConfig:
    return vjepa_config("vjepa-tiny")


def test_fake_official_checkpoint_loads_bit_for_bit(tmp_path, tiny):
    data = write_official_fake(tmp_path / "vit_tiny16.pth.tar", tiny)
    encoder, predictor = VJEPAEncoder(tiny), VJEPAPredictor(tiny)
    reports = load_vjepa_checkpoint(tmp_path / "vit_tiny16.pth.tar", encoder, predictor)
    assert reports["encoder"].ok and reports["predictor"].ok
    for module, part in ((encoder, "encoder"), (predictor, "predictor")):
        own = module.state_dict()
        assert set(own) == {k[len(PREFIX) :] for k in data[part]}
        for name, tensor in data[part].items():
            assert torch.equal(own[name[len(PREFIX) :]], tensor), name


def test_target_encoder_is_a_setting(tmp_path, tiny):
    data = write_official_fake(tmp_path / "ckpt.pth.tar", tiny, seed=1)
    encoder = VJEPAEncoder(tiny)
    load_vjepa_checkpoint(tmp_path / "ckpt.pth.tar", encoder, None, encoder_key="target_encoder")
    w = encoder.state_dict()["blocks.0.attn.qkv.weight"]
    assert torch.equal(w, data["target_encoder"][PREFIX + "blocks.0.attn.qkv.weight"])
    assert not torch.equal(w, data["encoder"][PREFIX + "blocks.0.attn.qkv.weight"])


def test_mismatches_are_listed_by_name(tmp_path, tiny):
    data = write_official_fake(tmp_path / "ok.pth.tar", tiny)
    enc = data["encoder"]
    enc.pop(PREFIX + "norm.bias")
    enc[PREFIX + "blocks.0.mlp.fc1.weight"] = torch.zeros(7, 7)
    enc[PREFIX + "cls_token"] = torch.zeros(1, 1, tiny.embed_dim)
    torch.save(data, tmp_path / "bad.pth.tar")
    with pytest.raises(CheckpointMismatchError) as err:
        load_vjepa_checkpoint(tmp_path / "bad.pth.tar", VJEPAEncoder(tiny))
    msg = str(err.value)
    assert "norm.bias" in msg and "blocks.0.mlp.fc1.weight" in msg and "cls_token" in msg

    encoder = VJEPAEncoder(tiny)
    report = load_vjepa_checkpoint(tmp_path / "bad.pth.tar", encoder, strict=False)["encoder"]
    assert report.missing == ["norm.bias"]
    assert report.unexpected == ["cls_token"]
    assert [m[0] for m in report.mismatched] == ["blocks.0.mlp.fc1.weight"]
    # What matched was loaded.
    assert torch.equal(encoder.state_dict()["blocks.1.attn.qkv.weight"], enc[PREFIX + "blocks.1.attn.qkv.weight"])


def test_missing_entry_and_missing_file_are_clear(tmp_path, tiny):
    torch.save({"model": {}}, tmp_path / "other.pth")
    with pytest.raises(CheckpointMismatchError, match="no 'encoder' entry"):
        load_vjepa_checkpoint(tmp_path / "other.pth", VJEPAEncoder(tiny))
    with pytest.raises(FileNotFoundError, match="vitl16.pth.tar"):
        load_vjepa_checkpoint(tmp_path / "absent.pth.tar", VJEPAEncoder(tiny))


@pytest.mark.parametrize("size", ["vjepa-l", "vjepa-h"])
def test_released_sizes_have_the_official_names_and_shapes(size):
    # Built on the meta device: names and shapes without allocating 300-600M parameters.
    c = vjepa_config(size)
    with torch.device("meta"):
        encoder, predictor = VJEPAEncoder(c), VJEPAPredictor(c)
    assert {k: tuple(v.shape) for k, v in encoder.state_dict().items()} == official_encoder_shapes(c)
    assert {k: tuple(v.shape) for k, v in predictor.state_dict().items()} == official_predictor_shapes(c)
    assert official_encoder_shapes(c)["pos_embed"] == (1, 1568, c.embed_dim)
