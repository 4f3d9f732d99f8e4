"""Precomputed backbone features: how Octo, pi0 and RoboFlamingo join the backbone comparison.

Those models live in other stacks (JAX, openpi, OpenFlamingo), so their tokens are computed there
and handed over as files, one per clip:

    <features_dir>/<clip_id>.npz
        features     (T, N, D) float16 or float32  tokens of each listed frame (N tokens of width D)
        frame_index  (T,) int64                    the clip frame each row belongs to (ascending, unique)
        model        () str                        the producing model, e.g. "octo-base-1.5"
        pretrained   () bool                       whether that model had its trained weights

Frames not listed have no features; asking for one is an error that names the clip and the frame.
Every clip of one directory must share N and D. Write files with `write_clip_features` (or numpy's
`np.savez` with the same four names from any stack). The functions take paths given by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch


@dataclass(frozen=True)
class ClipFeatures:
    """One clip's precomputed tokens.

    Attributes:
        features: (T, N, D) tokens.
        frame_index: (T,) clip frame of each row.
        model: the producing model.
        pretrained: whether it ran with trained weights.
    """

    features: np.ndarray
    frame_index: np.ndarray
    model: str
    pretrained: bool

    def rows(self, frames: np.ndarray | list[int], clip_id: str = "?") -> np.ndarray:
        """The rows of the given clip frames: (K,) -> (K, N, D)."""
        frames = np.asarray(frames, dtype=np.int64)
        pos = np.searchsorted(self.frame_index, frames)
        pos_c = np.clip(pos, 0, len(self.frame_index) - 1)
        bad = frames[self.frame_index[pos_c] != frames]
        if bad.size:
            raise KeyError(
                f"precomputed {self.model} features of clip {clip_id!r} have no frame(s) {bad.tolist()[:10]}; "
                "recompute the features for every valid frame of the clip"
            )
        return self.features[pos_c]


def write_clip_features(path: str | Path, features: np.ndarray, frame_index: np.ndarray, model: str, pretrained: bool) -> None:
    """Write one clip's features in the format above (the file is written whole, then renamed)."""
    features = np.asarray(features)
    frame_index = np.asarray(frame_index, dtype=np.int64)
    if features.ndim != 3 or features.shape[0] != frame_index.shape[0]:
        raise ValueError(f"features must be (T, N, D) with T = len(frame_index); got {features.shape} and {frame_index.shape}")
    if np.any(np.diff(frame_index) <= 0):
        raise ValueError("frame_index must be strictly ascending")
    path = Path(path)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, features=features, frame_index=frame_index, model=np.array(model), pretrained=np.array(bool(pretrained)))
    tmp.replace(path)


def read_clip_features(path: str | Path) -> ClipFeatures:
    """Read and check one clip's features file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no precomputed features at {path}; write them with write_clip_features (format in {__name__})")
    with np.load(path, allow_pickle=False) as z:
        missing = {"features", "frame_index", "model", "pretrained"} - set(z.files)
        if missing:
            raise ValueError(f"{path} lacks {sorted(missing)}; see the format in {__name__}")
        out = ClipFeatures(z["features"], z["frame_index"].astype(np.int64), str(z["model"]), bool(z["pretrained"]))
    if out.features.ndim != 3 or len(out.features) != len(out.frame_index):
        raise ValueError(f"{path}: features {out.features.shape} do not match frame_index {out.frame_index.shape}")
    if np.any(np.diff(out.frame_index) <= 0):
        raise ValueError(f"{path}: frame_index is not strictly ascending")
    return out


class FeatureBank:
    """All clips of one features directory, read on first use."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"precomputed features directory {self.root} does not exist")
        self._clips: dict[str, ClipFeatures] = {}

    def clip(self, clip_id: str) -> ClipFeatures:
        """The features of one clip."""
        if clip_id not in self._clips:
            self._clips[clip_id] = read_clip_features(self.root / f"{clip_id}.npz")
        return self._clips[clip_id]

    def lookup(self, clip_ids: list[str], frames: list[int]) -> torch.Tensor:
        """Features of (clip, frame) pairs as one float32 batch (B, N, D)."""
        rows = [self.clip(c).rows([f], c)[0] for c, f in zip(clip_ids, frames, strict=True)]
        return torch.from_numpy(np.stack(rows).astype(np.float32))

