"""The policy Dataset over labelled clips, and the split by clip."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from embodiswap.models.policy.augment import AugmentSettings
from embodiswap.models.policy.data import PolicyFrames, split_by_clip
from embodiswap.models.policy.mirror import flip_label, flip_point, flip_pose


@dataclass(frozen=True)
class Clip:
    clip_id: str
    K: np.ndarray
    frames: np.ndarray
    index: np.ndarray
    label: np.ndarray
    proprio: np.ndarray
    location: np.ndarray


def make_clip(clip_id: str, valid: list[int], t: int = 8, seed: int = 0) -> Clip:
    rng = np.random.default_rng(seed)
    n = len(valid)
    proprio = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
    proprio[:, :3, 3] = rng.normal(size=(n, 3))
    frames = np.zeros((t, 48, 64, 3), np.uint8)
    frames[:] = (np.arange(t) * 20).reshape(t, 1, 1, 1)  # each frame its own grey level
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    return Clip(clip_id, K, frames, np.array(valid), rng.normal(size=(n, 9)).astype(np.float32), proprio, rng.normal(size=(n, 3)).astype(np.float32))


def test_split_holds_out_whole_clips():
    ids = [f"c{i}" for i in range(10)]
    train, val = split_by_clip(ids, 0.2, seed=3)
    assert len(val) == 2 and not set(train) & set(val) and sorted(train + val) == ids
    assert split_by_clip(ids, 0.2, seed=3) == (train, val)
    assert split_by_clip(["a"], 0.2) == (["a"], [])
    assert len(split_by_clip(["a", "b"], 0.01)[1]) == 1 and len(split_by_clip(["a", "b"], 0.99)[0]) == 1


def test_only_valid_frames_with_their_labels_and_mirroring():
    clips = [make_clip("a", [1, 3, 4]), make_clip("b", [0, 6], seed=1)]
    ds = PolicyFrames(clips, AugmentSettings(out_size=32), train=True, seed=0)
    assert len(ds) == 5 and ds.labels().shape == (5, 9)
    seen_flip = seen_plain = False
    for i in range(len(ds)):
        item = ds[i]
        c, j = ds._items[i]
        clip = clips[c]
        assert item["clip_id"] == clip.clip_id and item["frame"] == clip.index[j]
        assert item["frames"].shape == (3, 32, 32)
        # The grey level says which frame was read.
        assert item["frames"].mean().item() == pytest.approx(clip.index[j] * 20 / 255, abs=1e-3)
        if item["flipped"]:
            seen_flip = True
            np.testing.assert_allclose(item["label"], flip_label(clip.label[j].astype(np.float64)), rtol=1e-6)
            np.testing.assert_allclose(item["proprio"], flip_pose(clip.proprio[j].astype(np.float64)), rtol=1e-6)
            np.testing.assert_allclose(item["location"], flip_point(clip.location[j].astype(np.float64)), rtol=1e-6)
        else:
            seen_plain = True
            np.testing.assert_allclose(item["label"], clip.label[j])
    assert seen_flip and seen_plain  # both branches ran (seeded)


def test_epochs_draw_again_and_repeat_after_a_resume():
    clip = make_clip("a", list(range(8)))
    clip.frames[:] = np.random.default_rng(0).integers(0, 255, clip.frames.shape, dtype=np.uint8)
    ds = PolicyFrames([clip], AugmentSettings(out_size=16), train=True, seed=0)
    first = [ds[i]["frames"] for i in range(8)]
    ds.set_epoch(1)
    second = [ds[i]["frames"] for i in range(8)]
    assert not all(torch.equal(a, b) for a, b in zip(first, second))
    again = PolicyFrames([clip], AugmentSettings(out_size=16), train=True, seed=0)
    again.set_epoch(1)
    assert all(torch.equal(again[i]["frames"], second[i]) for i in range(8))
    evaluation = PolicyFrames([clip], AugmentSettings(out_size=16), train=False)
    assert not any(evaluation[i]["flipped"] for i in range(8))


def test_clip_input_and_loader():
    clip = make_clip("a", [0, 5])
    ds = PolicyFrames([clip], AugmentSettings(out_size=32), train=False, clip_frames=4)
    x = ds[1]["frames"]
    assert x.shape == (3, 4, 32, 32)
    np.testing.assert_allclose(x.mean(dim=(0, 2, 3)).numpy(), np.array([2, 3, 4, 5]) * 20 / 255, atol=1e-3)
    x0 = ds[0]["frames"]  # before the clip's start the first frame repeats
    np.testing.assert_allclose(x0.mean(dim=(0, 2, 3)).numpy(), np.zeros(4), atol=1e-6)
    b = next(iter(DataLoader(ds, batch_size=2)))
    assert b["frames"].shape == (2, 3, 4, 32, 32) and b["label"].shape == (2, 9) and b["clip_id"] == ["a", "a"]


def test_clips_to_error_table_end_to_end():
    """Labelled clips -> Dataset -> training steps -> held-out predictions -> errors beside both baselines."""
    from embodiswap.models.policy.metrics import errors_with_baselines, table_markdown
    from embodiswap.models.policy.policy import TrainSettings, build_policy, make_optimizer, predict_loader, training_step
    from embodiswap.models.policy.probe import ProbeSettings, action_inputs

    torch.manual_seed(0)
    clips = [make_clip(f"c{i}", [0, 2, 3, 5], seed=i) for i in range(4)]
    train_ids, val_ids = split_by_clip([c.clip_id for c in clips], 0.25)
    policy = build_policy("vjepa-tiny", action_inputs("pour"), allow_random=True, probe=ProbeSettings(dim=32, num_heads=4))
    size = AugmentSettings(out_size=policy.backbone.info.img_size)
    train = PolicyFrames([c for c in clips if c.clip_id in train_ids], size, train=True)
    held = PolicyFrames([c for c in clips if c.clip_id in val_ids], size, train=False)
    opt = make_optimizer(policy, TrainSettings())
    for epoch in range(2):
        train.set_epoch(epoch)
        for b in DataLoader(train, batch_size=4, shuffle=True):
            assert np.isfinite(training_step(policy, opt, b, lr=1e-3))
    out = predict_loader(policy, DataLoader(held, batch_size=3))
    assert out["pred"].shape == (4, 9) and set(out["clip_id"]) == set(val_ids)
    errs = errors_with_baselines(out["pred"], out["label"], train.labels())
    assert set(errs) == {"model", "no_motion", "train_mean"} and all(e.n == 4 for e in errs.values())
    assert "RANDOM" in table_markdown({"pour": errs}, "vjepa-tiny", pretrained=False, synthetic=True)
