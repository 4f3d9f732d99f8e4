"""What every export shares: which clips, their frames and labels, the output folder's rules.

An exported episode is one clip whose `labels` step is done: its composited frames
(`composite/rgb`), the proprioception as the labels store it (`labels/proprio`, the current
gripper pose T_camera_gripper, flattened row-major to 16 numbers), the 9-number relative pose
label (`labels/relative_pose`), its validity, and the action's name as the task. With
`valid_only`, only the frames with a valid label are kept (renumbered from 0, so timestamps
stay `frame_index / fps`).
"""

from __future__ import annotations

import os
import shutil
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from embodiswap.storage.dataset import Dataset, DatasetError

STATE_NAMES = [f"T_camera_gripper_{r}{c}" for r in range(4) for c in range(4)]
ACTION_NAMES = ["dx", "dy", "dz", "r11", "r21", "r31", "r12", "r22", "r32"]
REQUIRED_ARRAYS = ("composite/rgb", "labels/relative_pose", "labels/proprio", "labels/valid")


class ExportError(ValueError):
    """The export cannot be made as asked; the message names what and the fix."""


@dataclass
class Episode:
    """One clip as an episode.

    Attributes:
        clip_id: the clip.
        action: the task (open, close, pour, cut, place).
        fps: frames per second of the clip.
        K: (3, 3) intrinsics of `frames`, pixels.
        frames: (T, H, W, 3) uint8 composited frames.
        state: (T, 16) float32 T_camera_gripper, row-major (zeros on frames without a pose).
        action_label: (T, 9) float32 relative pose label (translation m + 6D rotation).
        valid: (T,) bool the frame's label is valid.
        source_index: (T,) int64 the frame's index in the clip (differs from 0..T-1 with valid_only).
        extra: the clip's attributes (source, extra, ...).
    """

    clip_id: str
    action: str
    fps: float
    K: np.ndarray
    frames: np.ndarray
    state: np.ndarray
    action_label: np.ndarray
    valid: np.ndarray
    source_index: np.ndarray
    extra: dict = field(default_factory=dict)

    @property
    def length(self) -> int:
        return int(self.frames.shape[0])


@dataclass
class Selection:
    """The clips an export takes, and those it leaves out with why."""

    clip_ids: list[str]
    skipped: dict[str, str]


def select_clips(ds: Dataset, clips: list[str] | None = None, *, valid_only: bool = False) -> Selection:
    """The clips whose `labels` step is done and whose arrays are all there.

    Raises:
        ExportError: an asked-for clip does not exist, or no clip can be exported.
    """
    have = ds.clip_ids()
    if clips:
        unknown = [c for c in clips if c not in have]
        if unknown:
            raise ExportError(f"no clip(s) {', '.join(unknown)} in {ds.path}. Fix: pick from {', '.join(have[:20])}")
    chosen, skipped = [], {}
    for cid in clips or have:
        clip = ds.clip(cid)
        marker = clip.step("labels")
        if marker is None or marker.status != "done":
            skipped[cid] = "labels step " + ("not run" if marker is None else marker.status)
            continue
        missing = [a for a in REQUIRED_ARRAYS if not clip.has_array(a)]
        if missing:
            skipped[cid] = f"arrays missing: {', '.join(missing)}"
            continue
        if valid_only and not np.asarray(clip.read_array("labels/valid")).any():
            skipped[cid] = "no frame with a valid label (--valid-only)"
            continue
        chosen.append(cid)
    if not chosen:
        why = "; ".join(f"{c}: {r}" for c, r in list(skipped.items())[:5])
        raise ExportError(f"no clip of {ds.path} can be exported ({why or 'the dataset has no clips'}). "
                          "Fix: finish the dataset with embodiswap run, or drop --valid-only")
    return Selection(chosen, skipped)


def read_episode(ds: Dataset, clip_id: str, *, valid_only: bool = False) -> Episode:
    """One clip's frames and labels as an `Episode`."""
    clip = ds.clip(clip_id)
    info = clip.info
    valid = np.asarray(clip.read_array("labels/valid"), dtype=bool)
    keep = np.flatnonzero(valid) if valid_only else np.arange(valid.shape[0])
    frames = clip.read_array("composite/rgb")
    proprio = np.asarray(clip.read_array("labels/proprio"), dtype=np.float64)
    rel = np.asarray(clip.read_array("labels/relative_pose"), dtype=np.float32)
    T = valid.shape[0]
    for name, a in (("composite/rgb", frames), ("labels/proprio", proprio), ("labels/relative_pose", rel)):
        if a.shape[0] != T:
            raise DatasetError(f"clip {clip_id}: {name} has {a.shape[0]} frames but labels/valid has {T}. "
                               "Fix: rerun the dataset (embodiswap run) so its steps agree")
    return Episode(clip_id=clip_id, action=info.action, fps=float(info.fps), K=np.asarray(info.K, dtype=np.float64),
                   frames=np.ascontiguousarray(frames[keep]),
                   # frames without a gripper pose (no hand) hold NaN in labels/proprio: 0 here (label_valid is False)
                   state=np.nan_to_num(proprio[keep].reshape(len(keep), 16), nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32),
                   action_label=rel[keep], valid=valid[keep], source_index=keep.astype(np.int64),
                   extra={"source": info.source, "hand": clip.acting_hand, "size": list(info.size), **info.extra})


def common_fps(ds: Dataset, clip_ids: list[str]) -> int:
    """The one integer frame rate of the clips (LeRobot keeps one int fps per dataset).

    Raises:
        ExportError: the clips' rates round to different integers.
    """
    rates = {cid: float(ds.clip(cid).info.fps) for cid in clip_ids}
    ints = {round(r) for r in rates.values()}
    if len(ints) > 1:
        by = {}
        for cid, r in rates.items():
            by.setdefault(round(r), []).append(cid)
        listing = "; ".join(f"{f} fps: {', '.join(c[:3])}{' ...' if len(c) > 3 else ''}" for f, c in sorted(by.items()))
        raise ExportError(f"the clips have different frame rates ({listing}); a LeRobot dataset has one. "
                          "Fix: export each rate separately with --clips")
    return ints.pop()


def frame_sizes(ds: Dataset, clip_ids: list[str]) -> tuple[int, int]:
    """The one (W, H) of the clips; exports with one image stream need a single size."""
    sizes = {tuple(ds.clip(c).info.size) for c in clip_ids}
    if len(sizes) > 1:
        raise ExportError(f"the clips have different frame sizes {sorted(sizes)}. Fix: export one size at a time with --clips "
                          "(or make the dataset with one --size)")
    return sizes.pop()


@contextmanager
def output_path(out: str | os.PathLike, *, force: bool, what: str,
                protect: tuple[str | os.PathLike, ...] = ()) -> Iterator[Path]:
    """A temporary sibling to write into, renamed to `out` when the block succeeds.

    Raises:
        ExportError: `out` exists and `force` is False, or `out` is, holds or lies inside one of
            `protect` (the dataset being exported: `--force` would replace it); nothing is touched.
    """
    out = Path(out)
    where = out.resolve()
    for keep in protect:
        keep = Path(keep).resolve()
        if where == keep or keep in where.parents or where in keep.parents:
            raise ExportError(f"--out {out} would {'replace' if where == keep or where in keep.parents else 'write inside'} "
                              f"the dataset {keep} being exported. Fix: choose an --out outside it")
    if out.exists() and not force:
        raise ExportError(f"{out} already exists. Fix: pass --force to replace it, or choose another --out")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{what}-{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True) if tmp.is_dir() else tmp.unlink(missing_ok=True)
        raise
    if out.exists():
        old = out.with_name(f".{out.name}.old-{uuid.uuid4().hex[:8]}")
        os.rename(out, old)
        os.rename(tmp, out)
        shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink(missing_ok=True)
    else:
        os.rename(tmp, out)


def tree_bytes(path: str | os.PathLike) -> int:
    """Bytes of a file, or of every file under a folder."""
    p = Path(path)
    if p.is_file():
        return p.stat().st_size
    return sum(f.stat().st_size for f in p.rglob("*") if f.is_file())


class Progress:
    """A progress bar over exported frames on stderr (plain lines when not on a terminal)."""

    def __init__(self, total: int, label: str, *, enabled: bool = True) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress as RichProgress, TextColumn, TimeElapsedColumn

        self._p = RichProgress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("frames"), TimeElapsedColumn(),
                               console=Console(file=sys.stderr), disable=not enabled, transient=False)
        self._p.start()
        self._t = self._p.add_task(label, total=total)

    def advance(self, n: int) -> None:
        self._p.advance(self._t, n)

    def close(self) -> None:
        self._p.stop()


def feature_stats(x: np.ndarray) -> dict[str, list]:
    """LeRobot's per-feature statistics over the first axis: min, max, mean, std, count, quantiles."""
    x = np.asarray(x, dtype=np.float64)
    qs = np.quantile(x, [0.01, 0.10, 0.50, 0.90, 0.99], axis=0) if len(x) else np.zeros((5,) + x.shape[1:])
    return {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(), "std": x.std(0).tolist(),
            "count": [int(len(x))], "q01": qs[0].tolist(), "q10": qs[1].tolist(), "q50": qs[2].tolist(),
            "q90": qs[3].tolist(), "q99": qs[4].tolist()}


def image_stats(frames: np.ndarray, *, max_samples: int = 64) -> dict[str, list]:
    """Per-channel image statistics in [0, 1], shaped (3, 1, 1) as LeRobot keeps them (sampled frames)."""
    idx = np.linspace(0, len(frames) - 1, num=min(len(frames), max_samples)).round().astype(int)
    px = frames[idx].reshape(-1, 3).astype(np.float64) / 255.0
    qs = np.quantile(px, [0.01, 0.10, 0.50, 0.90, 0.99], axis=0)

    def c(v) -> list:
        return np.asarray(v).reshape(3, 1, 1).tolist()

    return {"min": c(px.min(0)), "max": c(px.max(0)), "mean": c(px.mean(0)), "std": c(px.std(0)), "count": [int(len(frames))],
            "q01": c(qs[0]), "q10": c(qs[1]), "q50": c(qs[2]), "q90": c(qs[3]), "q99": c(qs[4])}


def aggregate_stats(per_episode: list[dict[str, dict[str, list]]]) -> dict[str, dict[str, list]]:
    """Dataset statistics from per-episode ones (weighted means and pooled variance; quantiles
    as the count-weighted mean of the episodes', as LeRobot aggregates them)."""
    out: dict[str, dict[str, list]] = {}
    for key in per_episode[0]:
        s = [e[key] for e in per_episode]
        n = np.array([e["count"][0] for e in s], dtype=np.float64)
        w = (n / n.sum()).reshape((-1,) + (1,) * np.asarray(s[0]["mean"]).ndim)
        means = np.array([e["mean"] for e in s])
        mean = (w * means).sum(0)
        var = (w * (np.array([e["std"] for e in s]) ** 2 + (means - mean) ** 2)).sum(0)
        agg = {"min": np.min([e["min"] for e in s], 0).tolist(), "max": np.max([e["max"] for e in s], 0).tolist(),
               "mean": mean.tolist(), "std": np.sqrt(var).tolist(), "count": [int(n.sum())]}
        for q in ("q01", "q10", "q50", "q90", "q99"):
            agg[q] = (w * np.array([e[q] for e in s])).sum(0).tolist()
        out[key] = agg
    return out
