"""What the policy reads from a dataset, and the files of a trained policy's folder.

Clips: `usable_clips` lists the clips whose `labels` step is done (the others are named with the
reason they are left out), `read_labelled_clip` reads one clip's composited frames with its labels.
Only the valid frames carry a label; the frames array is kept whole so a video backbone can look at
the frames before a labelled one.

A trained policy's folder (`PolicyRunDir`): `config.json` (what was trained, on what), `split.json`
(the held-out clips), `checkpoint.pt` (the last finished epoch: model, optimiser, scheduler, epoch,
RNG state; rewritten atomically every epoch), `model.pt` (the final trainable weights),
`history.json` (losses), `loss.png`, `train.rrd`, `summary.json` and, after evaluation, `eval.md`
and `eval.json`. Checkpoints are read with `weights_only=True`: loading one runs no pickled code.
"""

from __future__ import annotations

import json
import os
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from embodiswap.storage.dataset import Dataset, DatasetError

LABEL_ARRAYS = ("composite/rgb", "labels/relative_pose", "labels/proprio", "labels/location", "labels/valid")


@dataclass(frozen=True)
class LabelledClip:
    """One clip's composited frames and the labels of its valid frames.

    Attributes:
        clip_id: the clip's id in the dataset.
        action: the action the clip shows.
        source: the clip's source name ("synthetic", "epic:P01_01", ...).
        K: (3, 3) intrinsics of `frames`, pixels.
        frames: (T, H, W, 3) uint8, every composited frame of the clip.
        index: (N,) int64 time index of each valid (labelled) frame, ascending.
        label: (N, 9) float32 relative pose of each valid frame: translation (m) + 6D rotation.
        proprio: (N, 4, 4) float32 current gripper pose in the camera frame, metres.
        location: (N, 3) float32 action location in the camera frame, metres (zeros where the
            dataset stores a placeholder; see `location_kind`), or, read with location="start",
            where the action began (`labels/start`).
        lookahead_frames: the label's look-ahead k in frames.
        location_kind: what `location` holds ("placeholder", "target", "target + noise 0.02 m", "start").
        fps: the clip's frame rate (the look-ahead in seconds is lookahead_frames / fps).
    """

    clip_id: str
    action: str
    source: str
    K: np.ndarray
    frames: np.ndarray
    index: np.ndarray
    label: np.ndarray
    proprio: np.ndarray
    location: np.ndarray
    lookahead_frames: int
    location_kind: str
    fps: float

    @property
    def synthetic(self) -> bool:
        """True for clips of the synthetic source."""
        return self.source == "synthetic"


@dataclass
class ClipListing:
    """The clips of a dataset a policy can use, by action, and those it cannot, with why.

    Attributes:
        by_action: action -> sorted clip ids whose labels are done.
        skipped: clip id -> reason it is left out.
        sources: clip id -> source name of every usable clip.
    """

    by_action: dict[str, list[str]] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)


def open_dataset(path: str | os.PathLike) -> Dataset:
    """Open a dataset read-only, with a message that says what to do when it is not there."""
    p = Path(path)
    if not p.exists():
        raise DatasetError(f"dataset {p} does not exist; make one with: embodiswap run --out {p} ...")
    return Dataset.open(p, mode="r")


def usable_clips(dataset: Dataset, actions: list[str] | None = None) -> ClipListing:
    """The clips whose `labels` step is done and which have every array the policy reads.

    Args:
        dataset: an open dataset.
        actions: keep only these actions (None: all).
    """
    out = ClipListing()
    for cid in dataset.clip_ids():
        clip = dataset.clip(cid)
        attrs = clip.attrs
        action = attrs.get("action", "")
        if actions is not None and action not in actions:
            continue
        marker = clip.step("labels")
        if marker is None or marker.status != "done":
            state = "not run" if marker is None else marker.status
            why = f": {marker.reason}" if marker is not None and marker.reason else ""
            out.skipped[cid] = f"labels step {state}{why}"
            continue
        missing = [a for a in LABEL_ARRAYS if not clip.has_array(a)]
        if missing:
            out.skipped[cid] = f"labels marked done but arrays missing: {', '.join(missing)}"
            continue
        if not np.asarray(clip.read_array("labels/valid")).any():
            out.skipped[cid] = "no valid labelled frame (see labels/reason)"
            continue
        out.by_action.setdefault(action, []).append(cid)
        out.sources[cid] = str(attrs.get("source", ""))
    for ids in out.by_action.values():
        ids.sort()
    return out


IMAGE_ARRAYS = {"composite": "composite/rgb", "source": "source/rgb"}
"""The frames a policy can learn from: the robot composites, or the raw human frames (the ablation)."""


def read_labelled_clip(dataset: Dataset, clip_id: str, frames: bool = True, images: str = "composite",
                       location: str = "location") -> LabelledClip:
    """Read one clip's frames and the labels of its valid frames.

    Args:
        dataset: an open dataset.
        clip_id: the clip.
        frames: read the frames; False leaves `frames` empty (0, H, W, 3) when only the labels
            are needed (the training-mean baseline).
        images: "composite" (the robot composites) or "source" (the raw human frames, for the
            ablation that trains the same recipe without the robot swapped in).
        location: what `location` holds: "location" (`labels/location`, the action location) or
            "start" (`labels/start`, where the action began; the "progress" inputs).
    """
    if images not in IMAGE_ARRAYS:
        raise ValueError(f"images {images!r}: use one of {', '.join(IMAGE_ARRAYS)}")
    if location not in ("location", "start"):
        raise ValueError(f"location {location!r}: use 'location' or 'start'")
    clip = dataset.clip(clip_id)
    if location == "start" and not clip.has_array("labels/start"):
        raise DatasetError(f"clip {clip_id!r} has no labels/start (its labels were made before it existed); rerun "
                           f"`embodiswap run` on {dataset.path} to recompute the labels step, or train without --inputs progress")
    info = clip.info
    valid = np.asarray(clip.read_array("labels/valid"), dtype=bool)
    index = np.flatnonzero(valid).astype(np.int64)
    W, H = info.size
    name = IMAGE_ARRAYS[images]
    rgb = clip.read_array(name) if frames else np.zeros((0, H, W, 3), np.uint8)
    if frames and rgb.shape[0] != valid.shape[0]:
        raise DatasetError(f"clip {clip_id!r}: {name} has {rgb.shape[0]} frames but labels/valid {valid.shape[0]}; rerun the labels step")
    attrs = clip.attrs
    return LabelledClip(
        clip_id=clip_id,
        action=info.action,
        source=info.source,
        K=np.asarray(info.K, dtype=np.float64),
        frames=rgb,
        index=index,
        label=np.asarray(clip.read_array("labels/relative_pose"), dtype=np.float32)[index],
        proprio=np.asarray(clip.read_array("labels/proprio"), dtype=np.float32)[index],
        location=np.asarray(clip.read_array(f"labels/{location}"), dtype=np.float32)[index],
        lookahead_frames=int(attrs.get("labels_lookahead_frames", 0)),
        location_kind="start" if location == "start" else str(attrs.get("labels_location", "placeholder")),
        fps=float(info.fps),
    )


# --------------------------------------------------------------------------- a trained policy's folder


class PolicyRunDir:
    """The files of one trained (or training) policy; see the module docstring for the layout."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    config = property(lambda self: self.root / "config.json")
    split = property(lambda self: self.root / "split.json")
    checkpoint = property(lambda self: self.root / "checkpoint.pt")
    model = property(lambda self: self.root / "model.pt")
    history = property(lambda self: self.root / "history.json")
    loss_png = property(lambda self: self.root / "loss.png")
    recording = property(lambda self: self.root / "train.rrd")
    summary = property(lambda self: self.root / "summary.json")
    eval_md = property(lambda self: self.root / "eval.md")
    eval_json = property(lambda self: self.root / "eval.json")

    def create(self) -> None:
        """Make the folder."""
        self.root.mkdir(parents=True, exist_ok=True)

    def write_json(self, path: Path, data: Any) -> None:
        """Write JSON atomically (a temporary file renamed over the old one)."""
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
        tmp.write_text(json.dumps(data, indent=2, default=str))
        os.replace(tmp, path)

    def read_json(self, path: Path) -> Any:
        """Read one of the folder's JSON files, naming the folder when it is missing."""
        if not path.is_file():
            raise FileNotFoundError(f"{path} is missing: is {self.root} a model folder written by `embodiswap train`?")
        return json.loads(path.read_text())

    def save_torch(self, path: Path, data: dict) -> None:
        """torch.save atomically: a kill during the write leaves the previous file intact."""
        import torch

        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
        torch.save(data, tmp)
        os.replace(tmp, path)

    def load_torch(self, path: Path) -> dict:
        """Read a checkpoint written by `save_torch` (weights_only=True, onto the CPU)."""
        import torch

        if not path.is_file():
            raise FileNotFoundError(f"{path} is missing: is {self.root} a model folder written by `embodiswap train`?")
        return torch.load(path, map_location="cpu", weights_only=True)
