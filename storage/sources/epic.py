"""EPIC-KITCHENS-100 action clips: one clip per narration of the official annotation CSVs.

Reads `EPIC_100_train.csv` / `EPIC_100_validation.csv` (narration_id, participant_id, video_id,
..., start_frame, stop_frame, narration, verb, verb_class, ...), maps each row's verb class to the
paper's five actions through the official `EPIC_100_verb_classes.csv` (`VERB_CLASS_ACTIONS`:
open, close, pour, cut, and put -> place), skips every other verb, and makes one clip per kept
narration with id `epic-<narration_id>` (stable across runs), frames `start_frame..stop_frame`
(EPIC counts from 1, both ends included).

Both layouts of the dataset are read, per video:

- videos: `<root>/P01/videos/P01_01.MP4` (decoded by a seek to the clip's frames);
- extracted frames: `<root>/P01/rgb_frames/P01_01/frame_0000000001.jpg` (only the clip's files).

The frame rate comes from `EPIC_100_video_info.csv` when given, else from the video (a frames
folder needs the CSV). Intrinsics default to the EPIC GoPro prior (`EPIC_PRIOR_K` at 456x256),
scaled to the frame size. A missing video, a row past the video's end or an unreadable row
becomes a clip whose ingest step fails with that message; the other clips go on.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from embodiswap.storage import video as vio
from embodiswap.storage.sources import video_source

# verb class key (EPIC_100_verb_classes.csv "key") -> the paper's action
VERB_CLASS_ACTIONS: dict[str, str] = {"open": "open", "close": "close", "pour": "pour", "cut": "cut", "put": "place"}

# The EPIC-KITCHENS GoPro Hero7 (linear field of view) pinhole prior at 456x256 pixels, from
# MarionLepert/phantom (phantom/camera/camera_intrinsics_epic.json, MIT): fx = fy = 248.789,
# cx = 228, cy = 128, no distortion. About fx = 1047.5 at 1920x1080.
EPIC_PRIOR_SIZE: tuple[int, int] = (456, 256)
EPIC_PRIOR_K: tuple[tuple[float, ...], ...] = ((248.7892127911359, 0.0, 228.0), (0.0, 248.7892127911359, 128.0), (0.0, 0.0, 1.0))

REQUIRED_COLUMNS = ("narration_id", "participant_id", "video_id", "start_frame", "stop_frame", "verb_class")
FRAME_NAME = "frame_{:010d}.jpg"
VIDEO_SUFFIXES = (".MP4", ".mp4")


class EpicError(ValueError):
    """The EPIC inputs as a whole cannot be used (no annotations file, wrong columns, ...)."""


@dataclass(frozen=True)
class EpicRequest:
    """What to read from an EPIC-KITCHENS-100 copy.

    Attributes:
        root: the dataset root (holds P01/, P02/, ...).
        annotations: an official annotation CSV (EPIC_100_train.csv, EPIC_100_validation.csv).
        video_info: EPIC_100_video_info.csv (fps per video), or None to read fps from each video.
        verb_classes: EPIC_100_verb_classes.csv; None: the file of that name beside `annotations`.
        videos: keep only these video ids (empty: all).
        participants: keep only these participant ids (empty: all).
        actions: keep only these of the paper's actions.
        limit: at most this many clips (in file order), None for all.
        size: (W, H) to resize frames to; None keeps the source size.
        hand: the dominant hand given to every clip (EPIC does not say; boundaries can set it per clip).
        intrinsics: a JSON intrinsics file instead of the EPIC prior (calibrated at the source size).
    """

    root: Path
    annotations: Path
    video_info: Path | None = None
    verb_classes: Path | None = None
    videos: tuple[str, ...] = ()
    participants: tuple[str, ...] = ()
    actions: tuple[str, ...] = ("open", "close", "pour", "cut", "place")
    limit: int | None = None
    size: tuple[int, int] | None = None
    hand: str = "right"
    intrinsics: Path | None = None


@dataclass
class EpicScan:
    """The result of reading the annotations: the clip entries and what was left out.

    Attributes:
        entries: one per kept narration (clip id, source spec, attributes), failed ones included.
        skipped_verbs: verb class key -> rows skipped because the verb is not one of the actions.
        failed: clip id -> the problem, for the entries whose ingest will fail.
    """

    entries: list[dict[str, Any]] = field(default_factory=list)
    skipped_verbs: dict[str, int] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)


def read_csv_rows(path: Path, what: str, required: tuple[str, ...]) -> list[dict[str, str]]:
    """The rows of a CSV as dicts; refuses a missing file or missing columns, naming them."""
    if not path.is_file():
        raise EpicError(f"{what} {path} does not exist. Fix: give the path of the official {what} "
                        "(github.com/epic-kitchens/epic-kitchens-100-annotations)")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in required if c not in (reader.fieldnames or [])]
            if missing:
                raise EpicError(f"{what} {path} has no column(s) {', '.join(missing)} (it has: {', '.join(reader.fieldnames or [])}). "
                                f"Fix: give the official {what}")
            return [dict(row, _line=str(reader.line_num)) for row in reader]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise EpicError(f"{what} {path} cannot be read as CSV ({exc}). Fix: give the official {what}") from exc


def read_verb_classes(path: Path) -> dict[int, str]:
    """verb class id -> key (e.g. 1 -> "put") from EPIC_100_verb_classes.csv."""
    rows = read_csv_rows(path, "verb classes CSV", ("id", "key"))
    try:
        return {int(r["id"]): r["key"].strip() for r in rows}
    except ValueError as exc:
        raise EpicError(f"verb classes CSV {path} has an id that is not an integer ({exc}). Fix: give the official file") from exc


def read_video_info(path: Path) -> dict[str, dict[str, Any]]:
    """video_id -> {"fps": float, "duration": seconds, "resolution": (W, H)} from EPIC_100_video_info.csv."""
    out = {}
    for r in read_csv_rows(path, "video info CSV", ("video_id", "fps")):
        try:
            res = tuple(int(v) for v in r.get("resolution", "").lower().split("x")) if r.get("resolution") else None
            out[r["video_id"].strip()] = {"fps": float(r["fps"]), "duration": float(r.get("duration") or "nan"), "resolution": res}
        except ValueError:
            continue  # a bad row of the info file: that video falls back to its own fps
    return out


def _frames_folder(root: Path, participant: str, video_id: str) -> Path:
    return root / participant / "rgb_frames" / video_id


def find_video(root: Path, participant: str, video_id: str) -> tuple[str, Path] | None:
    """("video", file) or ("frames", folder) for a video id, or None when neither layout has it."""
    for suffix in VIDEO_SUFFIXES:
        p = root / participant / "videos" / f"{video_id}{suffix}"
        if p.is_file():
            return "video", p
    folder = _frames_folder(root, participant, video_id)
    if folder.is_dir():
        return "frames", folder
    return None


@lru_cache(maxsize=256)
def _probe(layout: str, path: str) -> tuple[int, int, int, float]:
    folder_first = Path(path) / FRAME_NAME.format(1) if layout == "frames" else None
    return video_source.probe_source(path, folder_first=folder_first)


def _int(row: dict[str, str], col: str) -> int:
    v = (row.get(col) or "").strip()
    if not re.fullmatch(r"-?\d+", v):
        raise ValueError(f"column {col} is {v!r}, not a frame number")
    return int(v)


def scan(req: EpicRequest) -> EpicScan:
    """Read the annotations and make one clip entry per kept narration.

    Raises:
        EpicError: the annotations, verb classes or video info cannot be read at all.
    """
    root = Path(req.root)
    if not root.is_dir():
        raise EpicError(f"EPIC root {root} is not a folder. Fix: give the folder that holds P01/, P02/, ... (--epic-root)")
    verb_path = Path(req.verb_classes) if req.verb_classes else Path(req.annotations).parent / "EPIC_100_verb_classes.csv"
    verbs = read_verb_classes(verb_path)
    info = read_video_info(Path(req.video_info)) if req.video_info else {}
    rows = read_csv_rows(Path(req.annotations), "annotations CSV", REQUIRED_COLUMNS)
    K_prior, K_size = np.asarray(EPIC_PRIOR_K), EPIC_PRIOR_SIZE
    out = EpicScan()
    for row in rows:
        if req.limit is not None and len(out.entries) >= req.limit:
            break
        nid = (row.get("narration_id") or "").strip()
        cid = "epic-" + (re.sub(r"[^A-Za-z0-9_.-]+", "-", nid) if nid else f"row-{row['_line']}")
        where = f"annotations CSV {req.annotations} line {row['_line']} ({nid or 'no narration_id'})"
        participant, vid = (row.get("participant_id") or "").strip(), (row.get("video_id") or "").strip()
        if req.videos and vid not in req.videos or req.participants and participant not in req.participants:
            continue
        try:
            verb_key = verbs[_int(row, "verb_class")]
        except (ValueError, KeyError) as exc:
            _fail(out, cid, f"{where}: verb_class cannot be read ({exc})", "fix the row (verb_class is an id of EPIC_100_verb_classes.csv)",
                  req, row)
            continue
        action = VERB_CLASS_ACTIONS.get(verb_key)
        if action is None or action not in req.actions:
            out.skipped_verbs[verb_key] = out.skipped_verbs.get(verb_key, 0) + 1
            continue
        try:
            start_frame, stop_frame = _int(row, "start_frame"), _int(row, "stop_frame")
            if start_frame < 1 or stop_frame < start_frame:
                raise ValueError(f"start_frame {start_frame}, stop_frame {stop_frame} (EPIC counts from 1, stop >= start)")
            if not participant or not vid:
                raise ValueError("participant_id or video_id is empty")
        except ValueError as exc:
            _fail(out, cid, f"{where}: the row cannot be read ({exc})", "fix the row in the CSV, or leave it out with --videos", req, row, action)
            continue
        found = find_video(root, participant, vid)
        if found is None:
            _fail(out, cid, f"video {vid} is not under {root} (looked for {participant}/videos/{vid}.MP4 and "
                  f"{participant}/rgb_frames/{vid}/)", "download the video (or its frames) into the EPIC root, or leave it out with --videos",
                  req, row, action)
            continue
        layout, path = found
        try:
            w0, h0, count, probed_fps = _probe(layout, str(path))
        except vio.SourceError as exc:
            _fail(out, cid, f"video {vid}: {exc.problem}", exc.fix, req, row, action)
            continue
        fps = info.get(vid, {}).get("fps") or (probed_fps if layout == "video" else None)
        if not fps:
            _fail(out, cid, f"video {vid} is a frames folder and its frame rate is unknown", "give --video-info EPIC_100_video_info.csv",
                  req, row, action)
            continue
        if count and stop_frame > count:
            _fail(out, cid, f"{where}: frames {start_frame}..{stop_frame} are past the end of video {vid} ({count} frames, "
                  f"{count / fps:.2f} s)", "check the row against the video (is it the right video file?)", req, row, action)
            continue
        K, K_at = (K_prior, K_size) if req.intrinsics is None else (
            vio.read_intrinsics(req.intrinsics, width=w0, height=h0, source_size=(w0, h0)), (w0, h0))
        if req.intrinsics is None and abs(w0 / h0 - K_size[0] / K_size[1]) > 0.02:
            _fail(out, cid, f"video {vid} is {w0}x{h0}, not the 16:9 of the EPIC camera prior", "give --intrinsics FILE.json for this camera",
                  req, row, action)
            continue
        extra = _row_extra(row) | {"layout": layout, "intrinsics": "EPIC GoPro prior (456x256, scaled)" if req.intrinsics is None else "file"}
        out.entries.append(video_source.range_entry(
            cid, layout=layout, path=path, start=start_frame - 1, stop=stop_frame, action=action, hand=req.hand,
            source_name=f"epic:{vid}", fps=float(fps), K=K, K_size=K_at, size=req.size, source_size=(w0, h0), extra=extra,
            frame_name=FRAME_NAME, frame_base=1))
    return out


def _row_extra(row: dict[str, str]) -> dict[str, Any]:
    keep = ("narration_id", "participant_id", "video_id", "narration", "verb", "verb_class", "noun", "noun_class",
            "start_frame", "stop_frame", "start_timestamp", "stop_timestamp")
    return {"epic": {k: row[k] for k in keep if k in row and row[k] is not None}}


def _fail(out: EpicScan, cid: str, problem: str, fix: str, req: EpicRequest, row: dict[str, str], action: str = "place") -> None:
    vid = (row.get("video_id") or "").strip() or "unknown"
    out.entries.append(video_source.error_entry(cid, problem, fix, action=action, hand=req.hand, source_name=f"epic:{vid}",
                                                extra=_row_extra(row)))
    out.failed[cid] = problem


def prior_intrinsics(width: int, height: int) -> np.ndarray:
    """The EPIC GoPro prior K (3, 3) scaled to frames of `width` x `height` pixels."""
    return vio.scale_intrinsics(np.asarray(EPIC_PRIOR_K), EPIC_PRIOR_SIZE, (width, height))


__all__ = ["EpicError", "EpicRequest", "EpicScan", "VERB_CLASS_ACTIONS", "find_video", "prior_intrinsics", "scan"]
