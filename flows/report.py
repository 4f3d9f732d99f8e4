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


def contact_sheet(dataset: str | Path, out_png: str | Path, *, frames_per_clip: int = 4, tile_width: int = 240,
                  note: str = "") -> Path:
    """One row per clip: `frames_per_clip` evenly spaced frames, each the source above its composite.

    Clips without a composite yet show their source only. Returns the PNG path.
    """
    ds = Dataset.open(dataset, mode="r")
    rows = []
    for cid in ds.clip_ids():
        clip = ds.clip(cid)
        if not clip.has_array("source/rgb"):
            continue
        T = clip.info.num_frames
        idx = np.linspace(0, T - 1, min(frames_per_clip, T)).round().astype(int)
        valid_frames = clip.read_array("composite/valid") if clip.has_array("composite/valid") else np.zeros(T, bool)
        tiles = []
        for t in idx:  # one frame of each array at a time: a tile never needs the clip's images
            src = clip.read_array("source/rgb", frames=slice(t, t + 1))[0]
            comp = clip.read_array("composite/rgb", frames=slice(t, t + 1))[0] if clip.has_array("composite/rgb") else np.zeros_like(src)
            valid = bool(valid_frames[t])
            h = int(round(src.shape[0] * tile_width / src.shape[1]))
            a = _label(cv2.resize(src, (tile_width, h), interpolation=cv2.INTER_AREA), f"{cid} t={t}")
            b = _label(cv2.resize(comp, (tile_width, h), interpolation=cv2.INTER_AREA), "composite" + ("" if valid else " (invalid)"))
            tiles.append(np.concatenate([a, b], axis=0))
        row = np.concatenate(tiles, axis=1)
        rows.append(row)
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
