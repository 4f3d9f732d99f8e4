"""Load the official V-JEPA checkpoint files (`vitl16.pth.tar`, `vith16.pth.tar`) into our modules.

The released file is a dict with the top-level keys `encoder`, `predictor`, `target_encoder`,
`opt`, `scaler`, `epoch`, `loss`, `batch_size`, `world_size`, `lr`. Each model entry is the state
dict of a DistributedDataParallel-wrapped multi-mask wrapper, so every name starts with
`module.backbone.` (for example `module.backbone.blocks.0.attn.qkv.weight`). The loader strips that
prefix (or a bare `module.` / `backbone.`), checks every tensor's name and shape against the module,
and refuses to load on any difference unless told to be lenient.

The file is read with `weights_only=True` (no pickled code runs) onto the CPU; the caller moves the
modules afterwards.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import torch
from torch import nn

PREFIXES = ("module.backbone.", "module.", "backbone.")
EncoderKey = Literal["encoder", "target_encoder"]


class CheckpointMismatchError(ValueError):
    """A checkpoint's tensors do not match the module they are loaded into."""


@dataclass
class LoadReport:
    """What loading one state dict into one module found.

    Attributes:
        part: which entry of the file, e.g. "encoder".
        loaded: names loaded.
        missing: names the module has and the file lacks.
        unexpected: names the file has and the module lacks.
        mismatched: (name, shape in file, shape in module) for names whose shapes differ.
    """

    part: str
    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched: list[tuple[str, tuple[int, ...], tuple[int, ...]]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every name and shape matched."""
        return not (self.missing or self.unexpected or self.mismatched)

    def describe(self, limit: int = 20) -> str:
        """A human-readable summary listing up to `limit` names of each kind."""

        def cut(items: list) -> str:
            more = f" ... and {len(items) - limit} more" if len(items) > limit else ""
            return ", ".join(str(i) for i in items[:limit]) + more

        lines = [f"{self.part}: {len(self.loaded)} tensors loaded"]
        if self.missing:
            lines.append(f"  missing from the file ({len(self.missing)}): {cut(self.missing)}")
        if self.unexpected:
            lines.append(f"  unexpected in the file ({len(self.unexpected)}): {cut(self.unexpected)}")
        if self.mismatched:
            shown = [f"{n} file{tuple(a)} vs model{tuple(b)}" for n, a, b in self.mismatched]
            lines.append(f"  shape mismatches ({len(self.mismatched)}): {cut(shown)}")
        return "\n".join(lines)


def strip_prefix(state_dict: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Remove the DDP / wrapper prefix (`module.backbone.`, else `module.` or `backbone.`) from names."""
    out = {}
    for name, tensor in state_dict.items():
        for prefix in PREFIXES:
            if name.startswith(prefix):
                name = name[len(prefix) :]
                break
        out[name] = tensor
    return out


def check_state_dict(module: nn.Module, state_dict: Mapping[str, torch.Tensor], part: str) -> LoadReport:
    """Compare names and shapes of `state_dict` (prefix already stripped) with `module`'s."""
    own = module.state_dict()
    report = LoadReport(part=part)
    for name, tensor in state_dict.items():
        if name not in own:
            report.unexpected.append(name)
        elif tuple(tensor.shape) != tuple(own[name].shape):
            report.mismatched.append((name, tuple(tensor.shape), tuple(own[name].shape)))
        else:
            report.loaded.append(name)
    report.missing = [n for n in own if n not in state_dict]
    return report


def load_into(module: nn.Module, state_dict: Mapping[str, torch.Tensor], part: str, strict: bool = True) -> LoadReport:
    """Check and load one state dict into a module.

    Args:
        module: the target module.
        state_dict: tensors by name; wrapper prefixes are stripped here.
        part: the entry's name, for the report.
        strict: raise `CheckpointMismatchError` listing every difference; if False, load the
            matching tensors and return the report of what did not match.
    """
    sd = strip_prefix(state_dict)
    report = check_state_dict(module, sd, part)
    if strict and not report.ok:
        raise CheckpointMismatchError(
            f"checkpoint entry {part!r} does not match the {type(module).__name__} it is loaded into "
            f"(wrong size, e.g. a ViT-H file into vjepa-l?).\n{report.describe()}\n"
            "Pick the backbone that matches the file, or pass strict=False to load what matches."
        )
    module.load_state_dict({n: sd[n] for n in report.loaded}, strict=False)
    return report


def read_checkpoint(path: str | Path) -> dict:
    """Read a checkpoint file safely (`weights_only=True`, onto the CPU)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"V-JEPA checkpoint {path} does not exist; download vitl16.pth.tar or vith16.pth.tar from "
            "the facebookresearch/jepa README and pass its local path"
        )
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # the unpickler's errors name no file; say which one failed
        raise CheckpointMismatchError(f"could not read {path} as a torch checkpoint: {exc}") from exc
    if not isinstance(data, dict):
        raise CheckpointMismatchError(f"{path} holds a {type(data).__name__}, expected a dict of state dicts")
    return data


def load_vjepa_checkpoint(
    path: str | Path,
    encoder: nn.Module,
    predictor: nn.Module | None = None,
    encoder_key: EncoderKey = "encoder",
    strict: bool = True,
) -> dict[str, LoadReport]:
    """Load an official V-JEPA file into an encoder (and a predictor).

    Args:
        path: the local `.pth.tar` file.
        encoder: a `VJEPAEncoder` of the file's size.
        predictor: a `VJEPAPredictor`, or None to skip the predictor.
        encoder_key: "encoder" (the context encoder the predictor was trained with, the default)
            or "target_encoder" (the EMA encoder V-JEPA's own evaluations use).
        strict: raise on any missing, unexpected or mis-shaped tensor.

    Returns:
        A report per loaded entry ("encoder"/"target_encoder", "predictor").
    """
    data = read_checkpoint(path)
    wanted = [encoder_key] + (["predictor"] if predictor is not None else [])
    absent = [k for k in wanted if k not in data]
    if absent:
        raise CheckpointMismatchError(
            f"{path} has no {', '.join(map(repr, absent))} entry (it has {', '.join(map(repr, data))}); "
            "is it an official V-JEPA pre-training checkpoint?"
        )
    reports = {encoder_key: load_into(encoder, data[encoder_key], encoder_key, strict)}
    if predictor is not None:
        reports["predictor"] = load_into(predictor, data["predictor"], "predictor", strict)
    return reports
