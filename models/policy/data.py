"""The policy's torch Dataset over labelled clips held in memory, and the split by clip.

The clips come from the caller (the train flow reads them through `storage.policy_data`); any
object with the attributes of `LabelledClipLike` works. Only valid frames are samples. Each sample
is augmented with its own generator, seeded by (seed, epoch, sample), so an epoch is the same
after a resume and different from the next epoch.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
import torch
from torch.utils.data import Dataset

from embodiswap.models.policy.augment import AugmentSettings, augment
from embodiswap.models.policy.features import FeatureBank


class LabelledClipLike(Protocol):
    """What the Dataset reads of a clip (as `storage.policy_data.LabelledClip` has it).

    Attributes:
        clip_id: the clip's id.
        K: (3, 3) intrinsics of `frames`.
        frames: (T, H, W, 3) uint8, every frame of the clip.
        index: (N,) time index of each valid frame.
        label: (N, 9) relative pose of each valid frame.
        proprio: (N, 4, 4) current gripper pose, camera frame, metres.
        location: (N, 3) action location, camera frame, metres.
    """

    clip_id: str
    K: np.ndarray
    frames: np.ndarray
    index: np.ndarray
    label: np.ndarray
    proprio: np.ndarray
    location: np.ndarray


def split_by_clip(clip_ids: Sequence[str], val_fraction: float = 0.2, seed: int = 0) -> tuple[list[str], list[str]]:
    """Hold out whole clips (never frames of a training clip): (train ids, held-out ids), each sorted.

    With two or more clips at least one is held out and at least one trains; with one clip there
    is nothing to hold out and the held-out list is empty.
    """
    ids = sorted(set(clip_ids))
    if len(ids) < 2:
        return ids, []
    n_val = min(max(1, int(round(val_fraction * len(ids)))), len(ids) - 1)
    order = np.random.default_rng(seed).permutation(len(ids))
    val = sorted(ids[i] for i in order[:n_val])
    return sorted(set(ids) - set(val)), val


class PolicyFrames(Dataset):
    """Samples of valid frames: the backbone input, the label, the proprioception, the location.

    Each item is a dict: "frames" (3, S, S) float in [0, 1] ((3, T, S, S) for clip backbones,
    (N, D) tokens for precomputed ones), "label" (9,), "proprio" (4, 4), "location" (3,) float32,
    "clip_id" (str), "frame" (int), "flipped" (bool).
    """

    def __init__(
        self,
        clips: Sequence[LabelledClipLike],
        settings: AugmentSettings,
        train: bool,
        seed: int = 0,
        clip_frames: int = 0,
        features: FeatureBank | None = None,
    ):
        """
        Args:
            clips: labelled clips.
            settings: crop and flip settings; `out_size` must be the backbone's `img_size`.
            train: random crop and flip (True) or the centred square crop (False).
            seed: base seed of the per-sample generators.
            clip_frames: 0 for one frame; T for clip backbones: the T frames ending at the labelled
                one (the first frame repeated before the clip's start).
            features: precomputed tokens to return instead of pixels (no augmentation applies).
        """
        self.clips = list(clips)
        self.settings = settings
        self.train = train
        self.seed = seed
        self.clip_frames = clip_frames
        self.features = features
        self.epoch = 0
        self._items = [(c, j) for c, clip in enumerate(self.clips) for j in range(len(clip.index))]

    def set_epoch(self, epoch: int) -> None:
        """Change the augmentation draws (call once per epoch)."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self._items)

    def labels(self) -> np.ndarray:
        """(len, 9) all labels, unaugmented (for the train-mean baseline)."""
        return np.concatenate([np.asarray(c.label, np.float32) for c in self.clips]) if self.clips else np.zeros((0, 9), np.float32)

    def __getitem__(self, i: int) -> dict:
        c, j = self._items[i]
        clip = self.clips[c]
        t = int(clip.index[j])
        label = np.asarray(clip.label[j], np.float64)
        proprio = np.asarray(clip.proprio[j], np.float64)
        location = np.asarray(clip.location[j], np.float64)
        flipped = False
        if self.features is not None:
            x = self.features.lookup([clip.clip_id], [t])[0]
        else:
            if self.clip_frames:
                ts = np.clip(np.arange(t - self.clip_frames + 1, t + 1), 0, None)
                pixels = np.asarray(clip.frames[ts])  # (T, H, W, 3)
            else:
                pixels = np.asarray(clip.frames[t])  # (H, W, 3)
            rng = np.random.default_rng([self.seed, self.epoch, i])
            out = augment(pixels, clip.K, rng, self.settings, label, proprio, location, train=self.train)
            x, label, proprio, location, flipped = out.frame, out.label, out.proprio, out.location, out.flipped
        return {
            "frames": x,
            "label": torch.as_tensor(label, dtype=torch.float32),
            "proprio": torch.as_tensor(proprio, dtype=torch.float32),
            "location": torch.as_tensor(location, dtype=torch.float32),
            "clip_id": clip.clip_id,
            "frame": t,
            "flipped": flipped,
        }
