"""A manifest CSV of clips: the way to bring Ego4D, HOI4D or one's own recordings.

Columns (a header row; the first five are required, the others optional per row):

| column | meaning |
|---|---|
| `video` | a video file or a folder of frames; relative paths are relative to the manifest's folder |
| `start_frame` | first frame, 0-based (empty: 0) |
| `stop_frame` | one past the last frame, 0-based (empty: the end of the video) |
| `action` | open, close, pour, cut or place |
| `hand` | left or right (the dominant hand) |
| `clip_id` | the clip's id (default: `manifest-<video stem>-<start>-<stop>`) |
| `fps` | frame rate (default: the video's own; required for a folder of frames) |
| `intrinsics` | a camera intrinsics JSON file for the video's native size |
| `fov_deg` | horizontal field of view when no intrinsics file is given (default 90) |

One clip per row, decoded by a seek to its frames. A bad row (missing video, unknown action,
frames past the end) becomes a clip whose ingest fails with that message; the others go on.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from embodiswap.storage import video as vio
from embodiswap.storage.sources import video_source
from embodiswap.storage.sources.epic import EpicError, read_csv_rows

ACTIONS = ("open", "close", "pour", "cut", "place")
REQUIRED_COLUMNS = ("video", "start_frame", "stop_frame", "action", "hand")


def _opt_int(v: str | None, col: str) -> int | None:
    v = (v or "").strip()
    if not v:
        return None
    if not re.fullmatch(r"\d+", v):
        raise ValueError(f"{col} is {v!r}, not a frame number (0-based)")
    return int(v)


def scan(manifest: str | Path, *, size: tuple[int, int] | None = None) -> list[dict[str, Any]]:
    """One clip entry per manifest row (failed rows included, as clips whose ingest fails).

    Raises:
        EpicError: the manifest itself cannot be read (missing file or required columns).
    """
    manifest = Path(manifest)
    rows = read_csv_rows(manifest, "manifest CSV", REQUIRED_COLUMNS)
    entries, seen = [], set()
    for row in rows:
        where = f"manifest {manifest} line {row['_line']}"
        video = (row.get("video") or "").strip()
        path = (manifest.parent / video) if video and not Path(video).is_absolute() else Path(video)
        stem = re.sub(r"[^a-z0-9_-]+", "-", path.stem.lower()).strip("-") or "clip"
        action, hand = (row.get("action") or "").strip(), (row.get("hand") or "").strip()
        try:
            start, stop = _opt_int(row.get("start_frame"), "start_frame"), _opt_int(row.get("stop_frame"), "stop_frame")
            cid = (row.get("clip_id") or "").strip() or f"manifest-{stem}-{start or 0}-{stop if stop is not None else 'end'}"
            if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.\-]*", cid):
                raise ValueError(f"clip_id {cid!r} has characters other than letters, digits, _ . -")
        except ValueError as exc:
            cid = f"manifest-row-{row['_line']}"
            entries.append(_error(cid, f"{where}: {exc}", "fix the row", action, hand, video))
            continue
        if cid in seen:
            cid = f"{cid}-row-{row['_line']}"
        seen.add(cid)
        try:
            if action not in ACTIONS:
                raise ValueError(f"action {action!r} is not one of {', '.join(ACTIONS)}")
            if hand not in ("left", "right"):
                raise ValueError(f"hand {hand!r} is not left or right")
            if not video or not path.exists():
                raise FileNotFoundError(f"video {path} does not exist")
            layout = "frames" if path.is_dir() else "video"
            w0, h0, count, probed_fps = video_source.probe_source(path)
            fps_text = (row.get("fps") or "").strip()
            fps = float(fps_text) if fps_text else (probed_fps or None)
            if not fps or fps <= 0:
                raise ValueError(f"{path} is a frames folder and the row gives no fps")
            start = start or 0
            stop = count if stop is None else stop
            if stop <= start:
                raise ValueError(f"frames {start}..{stop} are empty (stop_frame is exclusive)")
            if count and stop > count:
                raise ValueError(f"frames {start}..{stop - 1} are past the end of {path.name} ({count} frames)")
            intr = (row.get("intrinsics") or "").strip()
            intr_path = (manifest.parent / intr) if intr and not Path(intr).is_absolute() else (Path(intr) if intr else None)
            fov = float(row["fov_deg"]) if (row.get("fov_deg") or "").strip() else (None if intr_path else 90.0)
            K = vio.read_intrinsics(intr_path, width=w0, height=h0, fov_deg=fov, source_size=(w0, h0))
        except (ValueError, FileNotFoundError, vio.SourceError) as exc:
            fix = exc.fix if isinstance(exc, vio.SourceError) else "fix the row (columns: video, start_frame, stop_frame, action, hand)"
            problem = exc.problem if isinstance(exc, vio.SourceError) else str(exc)
            entries.append(_error(cid, f"{where}: {problem}", fix, action, hand, video))
            continue
        files = vio.list_images(path) if layout == "frames" else None
        entry = video_source.range_entry(
            cid, layout=layout, path=path, start=start, stop=stop, action=action, hand=hand, source_name=f"manifest:{path.name}",
            fps=fps, K=K, K_size=(w0, h0), size=size, source_size=(w0, h0),
            extra={"manifest": {k: v for k, v in row.items() if k != "_line"}, "layout": layout})
        if files is not None:  # any names: store the range's own files
            entry["source"] |= {"frame_files": [str(f.resolve()) for f in files[start:stop]]}
        entries.append(entry)
    return entries


def _error(cid: str, problem: str, fix: str, action: str, hand: str, video: str) -> dict[str, Any]:
    return video_source.error_entry(cid, problem, fix, action=action if action in ACTIONS else "place", hand=hand,
                                    source_name=f"manifest:{Path(video).name or 'unknown'}", extra={})


__all__ = ["EpicError", "REQUIRED_COLUMNS", "scan"]
