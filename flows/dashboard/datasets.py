"""What the dashboard shows of a dataset: states per clip, per step and per action, failures with
their reasons, the settings it was made with; and single frames as JPEG for thumbnails.

Everything is read from the dataset itself (the steps' markers are the truth), through
`embodiswap.storage.dataset` and `flows.pipeline.summarize`, never from Prefect's run history.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from embodiswap.flows.dashboard.paths import DataRoot, OutsideDataRoot, check_clip_id
from embodiswap.flows.pipeline import summarize
from embodiswap.storage.dataset import Dataset, DatasetError
from embodiswap.tasks.dag import STEP_NAMES
from embodiswap.tasks.inspect import recording_path

# The image arrays a thumbnail can show: kind -> array name (T, H, W, 3) uint8.
FRAME_ARRAYS: dict[str, str] = {
    "source": "source/rgb",
    "inpaint": "inpaint/rgb",
    "render": "render/rgb",
    "composite": "composite/rgb",
}


class NotFound(LookupError):
    """No such dataset, clip, frame or recording; the message names it."""


def open_dataset(root: DataRoot, name: str) -> Dataset:
    """The dataset `<root>/<name>.zarr`, read only; `NotFound` if missing, `OutsideDataRoot` if unsafe."""
    path = root.dataset_path(name)
    if not path.is_dir():
        raise NotFound(f"no dataset {name!r} under the data root (looked for {name}.zarr)")
    clips = path / "clips"
    # the dataset's own levels: its clips folder and every clip folder stay inside the root
    for p in [clips, *(sorted(clips.iterdir()) if clips.is_dir() and root.inside(clips) else [])]:
        if p.is_symlink() and not root.inside(p):
            raise OutsideDataRoot(f"dataset {name!r}: {root._shown(p)} is a symlink that leads outside the data root")
    if clips.exists() and not root.inside(clips):
        raise OutsideDataRoot(f"dataset {name!r}: its clips folder leads outside the data root")
    try:
        return Dataset.open(path, mode="r")
    except DatasetError as exc:
        raise NotFound(f"dataset {name!r}: {exc}") from None


def open_clip(root: DataRoot, name: str, clip_id: str):
    """A clip of a dataset, read only, every folder and file of it checked to stay inside the root."""
    check_clip_id(clip_id)
    ds = open_dataset(root, name)
    if not ds.has_clip(clip_id):
        raise NotFound(f"no clip {clip_id!r} in dataset {name!r}")
    root.check_tree(ds.path / "clips" / clip_id, what=f"clip {clip_id!r}")
    return ds.clip(clip_id)


def check_writable_tree(root: DataRoot, name: str) -> None:
    """Before a run writes into a dataset: the dataset, its recordings and logs folders, at every
    level (clip, array, chunk file), stay inside the root."""
    path = root.dataset_path(name)
    stem = path.name.removesuffix(".zarr")
    for p, what in ((path, f"dataset {name!r}"), (path.with_name(f"{stem}.rrd"), f"recordings of {name!r}"),
                    (path.with_name(f"{stem}.logs"), f"logs of {name!r}")):
        if p.is_symlink() and not root.inside(p):
            raise OutsideDataRoot(f"{what}: {root._shown(p)} is a symlink that leads outside the data root")
        root.check_tree(p, what=what)


def per_action(summary: dict[str, Any]) -> dict[str, dict[str, int]]:
    """Clip states counted per action: {action: {done, failed, partial}}."""
    out: dict[str, dict[str, int]] = {}
    for c in summary["clips"].values():
        row = out.setdefault(c["action"] or "?", {"done": 0, "failed": 0, "partial": 0})
        row[c["state"]] += 1
    return dict(sorted(out.items()))


def progress(summary: dict[str, Any]) -> dict[str, int]:
    """Steps done (or failed) out of all steps of all clips."""
    total = len(STEP_NAMES) * len(summary["clips"])
    finished = sum(1 for c in summary["clips"].values() for s in c["steps"].values() if s["status"] != "pending")
    return {"finished_steps": finished, "total_steps": total}


def dataset_summary(root: DataRoot, name: str) -> dict[str, Any]:
    """Everything the dataset page shows, as JSON values."""
    ds = open_dataset(root, name)
    summary = summarize(ds)
    attrs = ds.attrs
    has_rrd = {cid: recording_path(ds.path, cid).is_file() for cid in summary["clips"]}
    for cid, c in summary["clips"].items():
        c["recording"] = has_rrd[cid]
    return {
        "name": name,
        "path": root.relative(ds.path),
        "robot": attrs.get("robot"),
        "created_by": attrs.get("created_by"),
        "image_codec": attrs.get("image_codec"),
        "settings": attrs.get("pipeline"),
        "request": attrs.get("request"),
        "steps": list(STEP_NAMES),
        "clips": summary["clips"],
        "clip_states": summary["clip_states"],
        "per_step": summary["per_step"],
        "per_action": per_action(summary),
        "progress": progress(summary),
        "failures": [
            {"clip": cid, "step": c["failed_step"], "reason": c["reason"]}
            for cid, c in summary["clips"].items() if c["state"] == "failed"
        ],
    }


def list_datasets(root: DataRoot) -> list[dict[str, Any]]:
    """One short summary per dataset under the root; one that cannot be read says why."""
    out = []
    for name in root.dataset_names():
        try:
            s = dataset_summary(root, name)
        except (NotFound, OutsideDataRoot, DatasetError) as exc:
            out.append({"name": name, "error": str(exc)})
            continue
        out.append({k: s[k] for k in ("name", "path", "robot", "clip_states", "per_action", "progress")}
                   | {"clips": len(s["clips"]), "failures": len(s["failures"])})
    return out


HANDS_LEFT_TILES = 8
"""Most hands-left frames the clip page shows."""


def hands_left_tiles(quality: dict | None, size, num_frames) -> list[dict[str, Any]]:
    """The frames where the quality step found a hand left, at most HANDS_LEFT_TILES spread over them
    (`report.hands_left_by_frame`, as the contact sheet picks them), each {"t": frame, "boxes":
    [[left, top, width, height]]} with the boxes in percent of the frame (the page lays them over
    the composite's thumbnail)."""
    from embodiswap.flows.report import hands_left_by_frame

    try:
        W, H = float(size[0]), float(size[1])
        n = int(num_frames)
    except (TypeError, ValueError, IndexError):
        return []
    return [{"t": t, "boxes": [[round(100 * x0 / W, 2), round(100 * y0 / H, 2), round(100 * max(x1 - x0, 1) / W, 2),
                                round(100 * max(y1 - y0, 1) / H, 2)] for x0, y0, x1, y1 in boxes]}
            for t, boxes in hands_left_by_frame(quality, n, HANDS_LEFT_TILES)]


def clip_detail(root: DataRoot, name: str, clip_id: str) -> dict[str, Any]:
    """A clip's attributes, its step markers (status, seconds, reason, when) and what it has to show."""
    clip = open_clip(root, name, clip_id)
    markers = clip.steps()
    steps = []
    for s in STEP_NAMES:
        m = markers.get(s)
        steps.append({"step": s, "status": m.status if m else "pending", "seconds": round(m.seconds, 3) if m else None,
                      "finished_at": m.finished_at if m else "", "reason": m.reason if m else "",
                      "error": m.error if m else None})
    from embodiswap.tasks.quality import OVERSIZE_RATIO

    attrs = clip.attrs
    frames = {kind: clip.has_array(arr) for kind, arr in FRAME_ARRAYS.items()}
    quality = attrs.get("quality") if isinstance(attrs.get("quality"), dict) else None
    return {
        "dataset": name, "clip": clip_id,
        "action": attrs.get("action"), "hand": clip.acting_hand, "fps": attrs.get("fps"),
        "size": attrs.get("size"), "num_frames": attrs.get("num_frames"), "source": attrs.get("source"),
        "quality": quality, "hands_left": hands_left_tiles(quality, attrs.get("size"), attrs.get("num_frames")),
        "not_wearer_frames": attrs.get("segment_not_wearer_frames") or 0,
        "skin_arm_frames": attrs.get("segment_skin_arm_frames") or 0,
        "oversize_ratio": OVERSIZE_RATIO,  # what quality's robot_actor_oversize_frames are over
        "steps": steps, "frames": frames,
        "recording": recording_path(clip.dataset.path, clip_id).is_file(),
    }


def frame_jpeg(root: DataRoot, name: str, clip_id: str, kind: str, t: int, max_width: int = 320,
               quality: int = 85) -> bytes:
    """Frame `t` of one image array of a clip as JPEG bytes, scaled down to at most `max_width` pixels."""
    import cv2

    if kind not in FRAME_ARRAYS:
        raise NotFound(f"no frame kind {kind!r}; known: {', '.join(FRAME_ARRAYS)}")
    clip = open_clip(root, name, clip_id)
    array = FRAME_ARRAYS[kind]
    if not clip.has_array(array):
        raise NotFound(f"clip {clip_id!r} of {name!r} has no {array} yet (its step has not run)")
    n = int(clip.attrs.get("num_frames") or 0)
    if not 0 <= t < n:
        raise NotFound(f"frame {t} is out of range: clip {clip_id!r} has {n} frames")
    rgb = np.asarray(clip.read_array(array, frames=t))  # (H, W, 3) uint8
    h, w = rgb.shape[:2]
    max_width = int(np.clip(max_width, 16, 1920))
    if w > max_width:
        rgb = cv2.resize(rgb, (max_width, max(1, round(h * max_width / w))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise RuntimeError(f"could not encode frame {t} of {array} as JPEG")
    return buf.tobytes()


def recording_file(root: DataRoot, name: str, clip_id: str) -> Path:
    """The clip's .rrd, checked to lie inside the data root."""
    clip = open_clip(root, name, clip_id)
    path = recording_path(clip.dataset.path, clip_id)
    if not path.is_file():
        raise NotFound(f"clip {clip_id!r} of {name!r} has no recording yet (its inspect step writes {path.name})")
    if not root.inside(path):
        raise OutsideDataRoot(f"the recording of clip {clip_id!r} leads outside the data root")
    return path.resolve()
