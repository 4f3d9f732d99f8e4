"""Every registered backbone: built by name, weights only from local files, tokens (B, N, D) out."""

from __future__ import annotations

import importlib.util
import re

import numpy as np
import pytest
import torch

from embodiswap.models.optional import MissingDependencyError
from embodiswap.models.policy.backbones import BACKBONES, TABLE_I, backbone_names, build_backbone
from embodiswap.models.policy.convnets import ResNet50
from embodiswap.models.policy.features import FeatureBank, read_clip_features, write_clip_features
from embodiswap.models.policy.policy import Policy
from embodiswap.models.policy.probe import NO_EXTRA_INPUTS, ProbeSettings
from embodiswap.models.registry import UnknownBackendError
from embodiswap.models.weights import MissingWeightsError

HAVE_TIMM = importlib.util.find_spec("timm") is not None
BIG = {"vjepa-l", "vjepa-h", "vjepa-h-384", "vjepa-l+T", "vjepa-h+T"}  # built on the meta device: names, not numbers
PRECOMPUTED = {"octo", "pi0", "roboflamingo"}


def _input_for(bb, n=2):
    info = bb.info
    if info.input == "frame":
        return torch.rand(n, 3, info.img_size, info.img_size)
    if info.input == "clip":
        return torch.rand(n, 3, 4, info.img_size, info.img_size)
    return torch.randn(n, 5, info.token_dim)


def _features_dir(tmp_path, dim=24):
    d = tmp_path / "feats"
    d.mkdir()
    for clip in ("c0", "c1"):
        write_clip_features(d / f"{clip}.npz", np.random.default_rng(0).normal(size=(3, 5, dim)).astype(np.float16), [0, 2, 5], "octo-base", True)
    return d


@pytest.mark.parametrize("name", backbone_names())
def test_every_registered_backbone(name, tmp_path):
    # Without weights and without allow_random, every backend refuses and says what to pass.
    with pytest.raises(MissingWeightsError, match=re.escape(name)):
        build_backbone(name)
    target = BACKBONES[name][0]
    if target.endswith(":TimmBackbone") and not HAVE_TIMM:
        with pytest.raises(MissingDependencyError, match=r"embodiswap\[timm\]"):
            build_backbone(name, allow_random=True)
        return
    if name in PRECOMPUTED:
        bb = build_backbone(name, weights=_features_dir(tmp_path))
        assert bb.info.pretrained is True and bb.info.input == "features"
    elif name in BIG:
        with torch.device("meta"):
            bb = build_backbone(name, allow_random=True)
        assert bb.info.pretrained is False and bb.info.token_dim in (1024, 1280) and bb.info.img_size in (224, 384)
        return
    else:
        bb = build_backbone(name, allow_random=True)
        assert bb.info.pretrained is False and bb.info.weights is None
    bb.eval()
    with torch.no_grad():
        tokens = bb(_input_for(bb))
    assert tokens.dim() == 3 and tokens.shape[0] == 2 and tokens.shape[2] == bb.info.token_dim
    # Any backbone plugs into the same probe.
    policy = Policy(bb, NO_EXTRA_INPUTS, ProbeSettings(dim=32, num_heads=4), train="probe")
    with torch.no_grad():
        assert policy(_input_for(bb)).shape == (2, 9)


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(UnknownBackendError, match="known: .*vjepa-l"):
        build_backbone("vjepa-xl")
    assert set(TABLE_I) <= set(BACKBONES)


def test_r3m_layout_loads_bit_for_bit_and_frozen_batchnorm_stays_frozen(tmp_path):
    # R3M's model.pt: {"r3m": state dict of a DataParallel R3M}, trunk under module.convnet.,
    # plus its language heads, which the adapter ignores.
    gen = torch.Generator().manual_seed(0)
    trunk = {k: (torch.randn(v.shape, generator=gen) if v.is_floating_point() else v) for k, v in ResNet50().state_dict().items()}
    sd = {f"module.convnet.{k}": v for k, v in trunk.items()}
    sd["module.lang_enc.weight"] = torch.zeros(3, 3)
    torch.save({"r3m": sd}, tmp_path / "model.pt")
    bb = build_backbone("r3m", weights=tmp_path / "model.pt")
    assert bb.info.pretrained is True
    for k, v in bb.net.state_dict().items():
        assert torch.equal(v, trunk[k]), k
    policy = Policy(bb, NO_EXTRA_INPUTS, ProbeSettings(dim=32, num_heads=4), train="probe")
    policy.train(True)
    assert bb.net.bn1.training is False  # frozen statistics never drift
    before = bb.net.bn1.running_mean.clone()
    policy(torch.rand(2, 3, 64, 64)).sum().backward()
    assert torch.equal(bb.net.bn1.running_mean, before)

    torch.save({"r3m": {"module.convnet.conv1.weight": torch.zeros(1)}}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="conv1.weight"):
        build_backbone("r3m", weights=tmp_path / "bad.pt")


def test_features_format_round_trip_and_lookup(tmp_path):
    d = _features_dir(tmp_path, dim=8)
    clip = read_clip_features(d / "c0.npz")
    assert clip.features.shape == (3, 5, 8) and clip.model == "octo-base" and clip.pretrained
    bank = FeatureBank(d)
    out = bank.lookup(["c0", "c1"], [2, 5])
    assert out.shape == (2, 5, 8) and out.dtype == torch.float32
    np.testing.assert_allclose(out[0].numpy(), clip.features[1].astype(np.float32))
    with pytest.raises(KeyError, match="frame"):
        bank.lookup(["c0"], [1])
    with pytest.raises(FileNotFoundError, match="c9"):
        bank.lookup(["c9"], [0])
    with pytest.raises(ValueError, match="ascending"):
        write_clip_features(d / "x.npz", np.zeros((2, 1, 1)), [3, 1], "m", False)


def test_backbones_and_stage_backends_share_one_registry_and_one_missing_weights_error():
    from embodiswap.models.registry import Registry, load_backend

    assert isinstance(BACKBONES, Registry)
    with pytest.raises(UnknownBackendError, match="unknown hands backend 'nope'; known: annotations"):
        load_backend("hands", "nope")
    with pytest.raises(UnknownBackendError, match="unknown backbone 'nope'; known: "):
        build_backbone("nope")
    # one except clause catches a backbone's and a pipeline adapter's missing weights
    caught = []
    for build in (lambda: build_backbone("vjepa-l"), lambda: load_backend("inpaint", "lama")):
        try:
            build()
        except MissingWeightsError as exc:
            caught.append(str(exc))
    assert len(caught) == 2 and "vjepa-l" in caught[0] and "big-lama.pt" in caught[1]
