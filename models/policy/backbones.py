"""Backbones behind one interface: pixels (or precomputed features) in, tokens (B, N, D) out.

Every Table I backbone plugs into the same probe (`probe.AttentionProbe` projects width D to its
own). Backbones are found by name in `BACKBONES`, a `models.registry.Registry` of "module:Class"
strings plus fixed settings, imported only when built; an unknown name lists the known ones.

Inputs: float RGB in [0, 1]; each backbone applies its own normalisation.
  - "frame": (B, 3, S, S) with S = `info.img_size`.
  - "clip": (B, 3, T, S, S) (V-JEPA + T, ResNet-3D).
  - "features": (B, N, D) tokens from a `features.FeatureBank` (Octo, pi0, RoboFlamingo).

Weights are always local files. With none, a backbone is built only when `allow_random=True`,
and its `info.pretrained` is False so every report can say so; without it the build fails with
`models.weights.MissingWeightsError`, the error of every adapter's missing weights. Nothing downloads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch
from torch import nn

from embodiswap.models.optional import require
from embodiswap.models.policy.checkpoint import load_into, load_vjepa_checkpoint, read_checkpoint
from embodiswap.models.policy.vjepa import (
    VJEPAConfig,
    VJEPAEncoder,
    VJEPAPredictor,
    fan_in_init,
    frame_to_tubelet,
    normalize_frames,
    single_frame_indices,
    vjepa_config,
)
from embodiswap.models.registry import Registry
from embodiswap.models.weights import MissingWeightsError

InputKind = Literal["frame", "clip", "features"]


@dataclass(frozen=True)
class BackboneInfo:
    """What a built backbone is, for reports and for the data pipeline.

    Attributes:
        name: registry name.
        input: "frame", "clip" or "features" (see the module docstring).
        token_dim: width D of the tokens.
        img_size: side S of the square input in pixels (0 for "features").
        pretrained: True only if trained weights were loaded.
        weights: the local weights path, or None.
        clip_frames: frames per clip for "clip" input (0 otherwise).
    """

    name: str
    input: InputKind
    token_dim: int
    img_size: int
    pretrained: bool
    weights: str | None
    clip_frames: int = 0


class Backbone(nn.Module):
    """Base class: subclasses set `self.info` and implement `forward(x) -> (B, N, D)`."""

    info: BackboneInfo

    def tunable_modules(self) -> list[nn.Module]:
        """Parts that may be fine-tuned with the probe ("predictor+probe"); the rest stays frozen."""
        return []


def _check_weights(name: str, weights: str | Path | None, allow_random: bool, what: str) -> str | None:
    if weights is None:
        if not allow_random:
            raise MissingWeightsError(
                f"backbone {name!r} needs local weights ({what}); pass weights=PATH / --checkpoint PATH, "
                "or allow_random=True for a run with random weights (reported as pretrained: False)"
            )
        return None
    if not Path(weights).exists():
        raise MissingWeightsError(f"weights for backbone {name!r} not found at {weights} ({what})")
    return str(weights)


# --------------------------------------------------------------------------- V-JEPA


def _vjepa_weights(weights: str | None, encoder: VJEPAEncoder, predictor: VJEPAPredictor | None,
                   encoder_key: str, strict: bool, random_init: str):
    """Load the official file into the encoder (and the predictor), or initialise them at random
    (`random_init`: "fan-in" or "vjepa", see `VJEPAFrameBackbone`); returns the load report or None."""
    if weights is not None:
        return load_vjepa_checkpoint(weights, encoder, predictor, encoder_key, strict)
    if random_init == "fan-in":
        for module in (encoder, predictor):
            if module is not None:
                fan_in_init(module)
    elif random_init != "vjepa":
        raise ValueError(f"random_init must be 'vjepa' or 'fan-in', got {random_init!r}")
    return None


class VJEPAFrameBackbone(Backbone):
    """One frame as the first tubelet through the frozen encoder, then the predictor's target tokens.

    Output: (B, Nt, D) predicted tokens of the future tubelets (1372 x D for the released models).
    """

    def __init__(
        self,
        name: str,
        size: str,
        weights: str | Path | None = None,
        allow_random: bool = False,
        encoder_key: Literal["encoder", "target_encoder"] = "encoder",
        num_future_tubelets: int | None = None,
        mask_index: int = 1,
        strict: bool = True,
        random_init: Literal["vjepa", "fan-in"] = "fan-in",
    ):
        """
        Args:
            name: registry name.
            size: V-JEPA size ("vjepa-tiny", "vjepa-l", "vjepa-h").
            weights: the official checkpoint file.
            allow_random: build with random weights when there is no file.
            encoder_key: which encoder of the file ("encoder", the predictor's own, by default).
            num_future_tubelets: future tubelets to predict (None: all of the 16-frame table).
            mask_index: the learned mask token used for the targets. Pre-training used token 0 for
                its 8 small blocks and token 1 for its 2 large ones; the future-tubelet target (7/8
                of the clip) is closest to the large-block masks, so 1 by default.
            strict: refuse a checkpoint with any missing, unexpected or mis-shaped tensor.
            random_init: without weights, "fan-in" (`vjepa.fan_in_init`, the default: the frame
                reaches the predictor's output, so a frozen random backbone still carries the
                image) or "vjepa" (the pre-training initialisation, which is made for training
                the encoder, not for freezing it). Ignored when weights are loaded.
        """
        super().__init__()
        config: VJEPAConfig = vjepa_config(size)
        weights = _check_weights(name, weights, allow_random, f"the official V-JEPA file for {size}, e.g. vitl16.pth.tar")
        self.config = config
        self.encoder = VJEPAEncoder(config)
        self.predictor = VJEPAPredictor(config)
        self.load_report = _vjepa_weights(weights, self.encoder, self.predictor, encoder_key, strict, random_init)
        ctx, tgt = single_frame_indices(config, num_future_tubelets)
        self.register_buffer("context_index", ctx, persistent=False)
        self.register_buffer("target_index", tgt, persistent=False)
        self.mask_index = mask_index
        self.info = BackboneInfo(name, "frame", config.embed_dim, config.img_size, weights is not None, weights)

    def tunable_modules(self) -> list[nn.Module]:
        return [self.predictor]

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) in [0, 1] -> (B, Nt, D)."""
        clip = frame_to_tubelet(normalize_frames(frames), self.config.tubelet_size)  # (B, 3, 2, S, S)
        grad = torch.is_grad_enabled() and any(p.requires_grad for p in self.encoder.parameters())
        with torch.set_grad_enabled(grad):
            context = self.encoder(clip, self.context_index)  # (B, Nc, D)
        return self.predictor(context, self.context_index, self.target_index, self.mask_index)


class VJEPAVideoBackbone(Backbone):
    """V-JEPA + T: the clip itself through the encoder, all its tokens out (no predictor)."""

    def __init__(
        self,
        name: str,
        size: str,
        weights: str | Path | None = None,
        allow_random: bool = False,
        encoder_key: Literal["encoder", "target_encoder"] = "encoder",
        strict: bool = True,
        random_init: Literal["vjepa", "fan-in"] = "fan-in",
    ):
        """Settings as `VJEPAFrameBackbone`'s (there is no predictor here)."""
        super().__init__()
        config = vjepa_config(size)
        weights = _check_weights(name, weights, allow_random, f"the official V-JEPA file for {size}")
        self.config = config
        self.encoder = VJEPAEncoder(config)
        self.load_report = _vjepa_weights(weights, self.encoder, None, encoder_key, strict, random_init)
        self.info = BackboneInfo(
            name, "clip", config.embed_dim, config.img_size, weights is not None, weights, clip_frames=config.num_frames
        )

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        """(B, 3, T, S, S) in [0, 1], T up to 16 -> (B, (T / 2) * grid^2, D)."""
        return self.encoder(normalize_frames(clip))


# --------------------------------------------------------------------------- timm (optional extra)


class TimmBackbone(Backbone):
    """A timm model (ResNet-50, MAE ViT-B/16, DINOv2, Hiera) with its final feature map as tokens."""

    def __init__(self, name: str, model_name: str, weights: str | Path | None = None, allow_random: bool = False, img_size: int = 224):
        """
        Args:
            name: registry name.
            model_name: the timm model name.
            weights: a local weights file in the format timm's pretrained loader reads for that model.
            allow_random: build with random weights when there is no file.
            img_size: input side in pixels.
        """
        super().__init__()
        weights = _check_weights(name, weights, allow_random, f"the {model_name} weights file for timm")
        timm = require("timm", what=f"the {name!r} backbone")
        kwargs: dict[str, Any] = {"pretrained": weights is not None, "num_classes": 0}
        if weights is not None:
            kwargs["pretrained_cfg_overlay"] = {"file": weights}  # local file: timm downloads nothing
        if "patch14" in model_name or "hiera" in model_name:
            kwargs["img_size"] = img_size
        self.model = timm.create_model(model_name, **kwargs)
        from timm.data import resolve_data_config  # timm is installed by now

        cfg = resolve_data_config({}, model=self.model)
        self.register_buffer("mean", torch.tensor(cfg["mean"]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(cfg["std"]).view(1, 3, 1, 1), persistent=False)
        self.num_prefix = int(getattr(self.model, "num_prefix_tokens", 0))
        dim = int(self.model.num_features)
        self.info = BackboneInfo(name, "frame", dim, img_size, weights is not None, weights)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        x = self.model.forward_features((frames - self.mean) / self.std)
        if x.dim() == 4:  # a feature map: NCHW (CNNs) or NHWC (Hiera)
            x = x.flatten(2).transpose(1, 2) if x.shape[1] == self.info.token_dim else x.flatten(1, 2)
        return x[:, self.num_prefix :]


# --------------------------------------------------------------------------- adapters (plain torch)


def _adapter_state_dict(data: dict, keys: tuple[str, ...], prefix: str, drop: tuple[str, ...]) -> dict:
    """Pick the state dict out of a checkpoint dict, keep `prefix` names (stripped), drop heads."""
    for key in keys:
        if key in data and isinstance(data[key], dict):
            data = data[key]
            break
    out = {}
    for name, tensor in data.items():
        if prefix and not name.startswith(prefix):
            continue
        name = name[len(prefix) :]
        if not name.startswith(drop):
            out[name] = tensor
    return out


class ResNetAdapter(Backbone):
    """R3M or VIP (ResNet-50 trunks saved under `module.convnet.`) or a torchvision ResNet-50 file."""

    def __init__(
        self,
        name: str,
        checkpoint_keys: tuple[str, ...] = (),
        prefix: str = "",
        weights: str | Path | None = None,
        allow_random: bool = False,
        strict: bool = True,
    ):
        """
        Args:
            name: registry name.
            checkpoint_keys: top-level keys that may hold the state dict ("r3m", "vip", "state_dict").
            prefix: the trunk's name prefix inside it ("module.convnet.").
            weights: the local checkpoint (R3M / VIP `model.pt`).
            allow_random: build with random weights when there is no file.
            strict: refuse any missing, unexpected or mis-shaped trunk tensor.
        """
        super().__init__()
        from embodiswap.models.policy.convnets import ResNet50

        weights = _check_weights(name, weights, allow_random, f"the {name} ResNet-50 checkpoint (model.pt)")
        self.net = ResNet50()
        if weights is not None:
            sd = _adapter_state_dict(read_checkpoint(weights), checkpoint_keys, prefix, ("fc.",))
            load_into(self.net, sd, name, strict)
        self.info = BackboneInfo(name, "frame", self.net.out_dim, 224, weights is not None, weights)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.net(normalize_frames(frames))


class VC1Backbone(Backbone):
    """VC-1 (a MAE-trained ViT-B/16 or ViT-L/16): patch tokens of the last block."""

    def __init__(self, name: str, variant: Literal["base", "large"] = "base", weights: str | Path | None = None, allow_random: bool = False, strict: bool = True):
        super().__init__()
        from embodiswap.models.policy.convnets import ViT2D

        weights = _check_weights(name, weights, allow_random, f"the VC-1 {variant} checkpoint (vc1_vit{variant[0]}.pth)")
        dim, depth, heads = (768, 12, 12) if variant == "base" else (1024, 24, 16)
        self.net = ViT2D(224, 16, dim, depth, heads)
        if weights is not None:
            sd = _adapter_state_dict(read_checkpoint(weights), ("model", "state_dict"), "", ("head.", "fc_norm.", "decoder", "mask_token"))
            load_into(self.net, sd, name, strict)
        self.info = BackboneInfo(name, "frame", dim, 224, weights is not None, weights)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.net(normalize_frames(frames))


KINETICS_MEAN = (0.43216, 0.394666, 0.37645)
KINETICS_STD = (0.22803, 0.22145, 0.216989)


class R3DBackbone(Backbone):
    """ResNet-3D-18 (torchvision `r3d_18` weights file) over a clip."""

    def __init__(self, name: str, weights: str | Path | None = None, allow_random: bool = False, clip_frames: int = 16, img_size: int = 112, strict: bool = True):
        super().__init__()
        from embodiswap.models.policy.convnets import R3D18

        weights = _check_weights(name, weights, allow_random, "the torchvision r3d_18 weights file")
        self.net = R3D18()
        if weights is not None:
            sd = _adapter_state_dict(read_checkpoint(weights), ("state_dict", "model"), "", ("fc.",))
            load_into(self.net, sd, name, strict)
        self.register_buffer("mean", torch.tensor(KINETICS_MEAN).view(1, 3, 1, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(KINETICS_STD).view(1, 3, 1, 1, 1), persistent=False)
        self.info = BackboneInfo(name, "clip", self.net.out_dim, img_size, weights is not None, weights, clip_frames=clip_frames)

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        return self.net((clip - self.mean) / self.std)


class PrecomputedBackbone(Backbone):
    """Octo, pi0, RoboFlamingo: tokens computed in their own stacks (`features.py` format)."""

    def __init__(self, name: str, model: str, weights: str | Path | None = None, allow_random: bool = False, token_dim: int | None = None):
        """
        Args:
            name: registry name.
            model: which model's features these are (for messages).
            weights: the features directory (one .npz per clip).
            allow_random: unused (there are no weights to randomise); kept for one signature.
            token_dim: D; read from the first file when not given.
        """
        super().__init__()
        from embodiswap.models.policy.features import FeatureBank, read_clip_features

        if weights is None:
            raise MissingWeightsError(
                f"backbone {name!r} reads {model} features computed in {model}'s own stack; pass the "
                "features directory as weights=DIR (format in embodiswap.models.policy.features)"
            )
        self.bank = FeatureBank(weights)
        files = sorted(Path(weights).glob("*.npz"))
        if not files:
            raise MissingWeightsError(f"features directory {weights} for backbone {name!r} holds no .npz files")
        first = read_clip_features(files[0])
        dim = token_dim or int(first.features.shape[-1])
        self.info = BackboneInfo(name, "features", dim, 0, first.pretrained, str(weights))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if features.dim() != 3 or features.shape[-1] != self.info.token_dim:
            raise ValueError(f"{self.info.name}: expected features (B, N, {self.info.token_dim}), got {tuple(features.shape)}")
        return features


# --------------------------------------------------------------------------- the registry

_HERE = "embodiswap.models.policy.backbones"
BACKBONES = Registry("backbone", {
    "vjepa-tiny": (f"{_HERE}:VJEPAFrameBackbone", {"size": "vjepa-tiny"}),
    "vjepa-l": (f"{_HERE}:VJEPAFrameBackbone", {"size": "vjepa-l"}),
    "vjepa-h": (f"{_HERE}:VJEPAFrameBackbone", {"size": "vjepa-h"}),
    "vjepa-h-384": (f"{_HERE}:VJEPAFrameBackbone", {"size": "vjepa-h-384"}),
    "vjepa-tiny+T": (f"{_HERE}:VJEPAVideoBackbone", {"size": "vjepa-tiny"}),
    "vjepa-l+T": (f"{_HERE}:VJEPAVideoBackbone", {"size": "vjepa-l"}),
    "vjepa-h+T": (f"{_HERE}:VJEPAVideoBackbone", {"size": "vjepa-h"}),
    "resnet50": (f"{_HERE}:TimmBackbone", {"model_name": "resnet50"}),
    "mae-vit-b16": (f"{_HERE}:TimmBackbone", {"model_name": "vit_base_patch16_224.mae"}),
    "dinov2": (f"{_HERE}:TimmBackbone", {"model_name": "vit_large_patch14_dinov2.lvd142m"}),
    "hiera-l": (f"{_HERE}:TimmBackbone", {"model_name": "hiera_large_224.mae_in1k_ft_in1k"}),
    # The same ResNet-50 without timm, from a torchvision weights file (resnet50-*.pth).
    "resnet50-torchvision": (f"{_HERE}:ResNetAdapter", {"checkpoint_keys": ("state_dict",), "prefix": ""}),
    "r3m": (f"{_HERE}:ResNetAdapter", {"checkpoint_keys": ("r3m",), "prefix": "module.convnet."}),
    "vip": (f"{_HERE}:ResNetAdapter", {"checkpoint_keys": ("vip",), "prefix": "module.convnet."}),
    "vc1": (f"{_HERE}:VC1Backbone", {"variant": "base"}),
    "resnet3d": (f"{_HERE}:R3DBackbone", {}),
    "octo": (f"{_HERE}:PrecomputedBackbone", {"model": "Octo"}),
    "pi0": (f"{_HERE}:PrecomputedBackbone", {"model": "pi0"}),
    "roboflamingo": (f"{_HERE}:PrecomputedBackbone", {"model": "RoboFlamingo"}),
})
# The Table I rows, in the paper's order (what compare-backbones runs by default).
TABLE_I = (
    "resnet50", "mae-vit-b16", "dinov2", "r3m", "vip", "vc1", "octo", "roboflamingo", "pi0",
    "resnet3d", "hiera-l", "vjepa-l+T", "vjepa-h", "vjepa-l",
)  # fmt: skip


def backbone_names() -> list[str]:
    """All registered backbone names."""
    return BACKBONES.names()


def build_backbone(name: str, weights: str | Path | None = None, allow_random: bool = False, **settings: Any) -> Backbone:
    """Build a registered backbone.

    Args:
        name: a name from `backbone_names()`.
        weights: local weights file (features directory for precomputed backbones).
        allow_random: with no weights, build with random weights (info.pretrained is then False).
        **settings: the class's own settings (e.g. `encoder_key`, `num_future_tubelets`).
    """
    return BACKBONES.build(name, name=name, weights=weights, allow_random=allow_random, **settings)

