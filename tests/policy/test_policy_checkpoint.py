"""The official V-JEPA checkpoint layout loads bit for bit; any difference is reported by name.

The fake file comes from the `vjepa_layout` fixture (conftest.py), built from the layout as
documented, not from our modules, so a renamed parameter fails here.
"""

from __future__ import annotations

import pytest
import torch

from embodiswap.models.policy.checkpoint import CheckpointMismatchError, load_vjepa_checkpoint
from embodiswap.models.policy.vjepa import VJEPAConfig, VJEPAEncoder, VJEPAPredictor, vjepa_config

PREFIX = "module.backbone."  # DistributedDataParallel("module.") around the multi-mask wrapper ("backbone.")

@pytest.fixture(scope="module")
def tiny() -> VJEPAConfig:
    return vjepa_config("vjepa-tiny")


def test_fake_official_checkpoint_loads_bit_for_bit(tmp_path, tiny, vjepa_layout):
    data = vjepa_layout.write(tmp_path / "vit_tiny16.pth.tar", tiny)
    encoder, predictor = VJEPAEncoder(tiny), VJEPAPredictor(tiny)
    reports = load_vjepa_checkpoint(tmp_path / "vit_tiny16.pth.tar", encoder, predictor)
    assert reports["encoder"].ok and reports["predictor"].ok
    for module, part in ((encoder, "encoder"), (predictor, "predictor")):
        own = module.state_dict()
        assert set(own) == {k[len(PREFIX) :] for k in data[part]}
        for name, tensor in data[part].items():
            assert torch.equal(own[name[len(PREFIX) :]], tensor), name


def test_target_encoder_is_a_setting(tmp_path, tiny, vjepa_layout):
    data = vjepa_layout.write(tmp_path / "ckpt.pth.tar", tiny, seed=1)
    encoder = VJEPAEncoder(tiny)
    load_vjepa_checkpoint(tmp_path / "ckpt.pth.tar", encoder, None, encoder_key="target_encoder")
    w = encoder.state_dict()["blocks.0.attn.qkv.weight"]
    assert torch.equal(w, data["target_encoder"][PREFIX + "blocks.0.attn.qkv.weight"])
    assert not torch.equal(w, data["encoder"][PREFIX + "blocks.0.attn.qkv.weight"])


def test_mismatches_are_listed_by_name(tmp_path, tiny, vjepa_layout):
    data = vjepa_layout.write(tmp_path / "ok.pth.tar", tiny)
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
def test_released_sizes_have_the_official_names_and_shapes(size, vjepa_layout):
    # Built on the meta device: names and shapes without allocating 300-600M parameters.
    c = vjepa_config(size)
    with torch.device("meta"):
        encoder, predictor = VJEPAEncoder(c), VJEPAPredictor(c)
    assert {k: tuple(v.shape) for k, v in encoder.state_dict().items()} == vjepa_layout.encoder_shapes(c)
    assert {k: tuple(v.shape) for k, v in predictor.state_dict().items()} == vjepa_layout.predictor_shapes(c)
    assert vjepa_layout.encoder_shapes(c)["pos_embed"] == (1, 1568, c.embed_dim)
