"""Pictures of a dataset: a contact sheet of source frames beside their composites."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from embodiswap.storage.dataset import Dataset


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (0, 0), (out.shape[1], 16), (0, 0, 0), -1)
    cv2.putText(out, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def hands_left_by_frame(quality: dict | None, num_frames: int, most: int) -> list[tuple[int, list[list[float]]]]:
    """The frames where the quality step found a hand left (`quality.hands_left_boxes`), at most
    `most` of them spread evenly over those frames in order, each (t, [[x0, y0, x1, y1], ...] pixels).
    Entries that are not [t, x0, y0, x1, y1] with t inside the clip are skipped."""
    by_frame: dict[int, list[list[float]]] = {}
    for b in (quality or {}).get("hands_left_boxes") or []:
        if isinstance(b, (list, tuple)) and len(b) == 5 and 0 <= int(b[0]) < num_frames:
            by_frame.setdefault(int(b[0]), []).append([float(v) for v in b[1:]])
    return [(t, by_frame[t]) for t in _spread(sorted(by_frame), most)]


def oversize_frames(quality: dict | None, num_frames: int, most: int) -> list[int]:
    """Of the frames where the robot is much larger than the arm (`quality.robot_actor_oversize_frames`),
    at most `most` spread evenly over them, in order; entries outside the clip are skipped."""
    return _spread(sorted({int(t) for t in (quality or {}).get("robot_actor_oversize_frames") or []
                           if isinstance(t, (int, np.integer)) and 0 <= int(t) < num_frames}), most)


def _spread(ts: list[int], most: int) -> list[int]:
    """At most `most` of the sorted frames `ts`, spread evenly over them (the first and last kept)."""
    if len(ts) <= most:
        return ts
    return [ts[i] for i in np.unique(np.linspace(0, len(ts) - 1, most).round().astype(int))]


def _tile(clip, t: int, tile_width: int, source_text: str, composite_text: str,
          boxes: list | None = None) -> np.ndarray:
    """Frame t's source above its composite (black before there is one), `tile_width` wide; `boxes`
    ([x0, y0, x1, y1] in the frame's pixels) drawn in red on the composite."""
    src = clip.read_array("source/rgb", frames=slice(t, t + 1))[0]  # one frame at a time
    comp = clip.read_array("composite/rgb", frames=slice(t, t + 1))[0] if clip.has_array("composite/rgb") else np.zeros_like(src)
    h = int(round(src.shape[0] * tile_width / src.shape[1]))
    comp = cv2.resize(comp, (tile_width, h), interpolation=cv2.INTER_AREA)
    k = tile_width / src.shape[1]
    for x0, y0, x1, y1 in boxes or []:
        cv2.rectangle(comp, (int(x0 * k) - 2, int(y0 * k) - 2), (int(round(x1 * k)) + 2, int(round(y1 * k)) + 2), (255, 0, 0), 1)
    return np.concatenate([_label(cv2.resize(src, (tile_width, h), interpolation=cv2.INTER_AREA), source_text),
                           _label(comp, composite_text)], axis=0)


def contact_sheet(dataset: str | Path, out_png: str | Path, *, frames_per_clip: int = 4, tile_width: int = 240,
                  note: str = "") -> Path:
    """One row per clip: `frames_per_clip` evenly spaced frames, each the source above its composite.

    Clips without a composite yet show their source only. A clip whose quality step found hands
    left in its composites (`quality.hands_left_boxes`) gets a second row of up to `frames_per_clip`
    of those frames, a red box round each hand the detector found; one with frames where the robot
    is much larger than the arm (`quality.robot_actor_oversize_frames`) a row of up to
    `frames_per_clip` of those. Returns the PNG path.
    """
    ds = Dataset.open(dataset, mode="r")
    rows = []
    for cid in ds.clip_ids():
        clip = ds.clip(cid)
        if not clip.has_array("source/rgb"):
            continue
        T = clip.info.num_frames
        valid_frames = clip.read_array("composite/valid") if clip.has_array("composite/valid") else np.zeros(T, bool)
        idx = np.linspace(0, T - 1, min(frames_per_clip, T)).round().astype(int)
        rows.append(np.concatenate([_tile(clip, int(t), tile_width, f"{cid} t={t}",
                                          "composite" + ("" if valid_frames[t] else " (invalid)")) for t in idx], axis=1))
        quality = clip.attrs.get("quality")
        left = hands_left_by_frame(quality, T, frames_per_clip)
        if left and clip.has_array("composite/rgb"):
            rows.append(np.concatenate([_tile(clip, t, tile_width, f"{cid} t={t}", "hand left (quality)", boxes)
                                        for t, boxes in left], axis=1))
        over = oversize_frames(quality, T, frames_per_clip)
        if over and clip.has_array("composite/rgb"):
            from embodiswap.tasks.quality import OVERSIZE_RATIO

            rows.append(np.concatenate([_tile(clip, t, tile_width, f"{cid} t={t}", f"robot over {OVERSIZE_RATIO:g}x the arm (quality)")
                                        for t in over], axis=1))
    if not rows:
        raise ValueError(f"{dataset} has no clips with frames to show")
    width = max(r.shape[1] for r in rows)
    sheet = np.concatenate([np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0))) for r in rows], axis=0)
    if note:
        sheet = np.concatenate([_label(np.zeros((18, width, 3), np.uint8), note), sheet], axis=0)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_png), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return out_png
