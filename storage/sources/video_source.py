"""A video file, a folder of images or a single image as one clip of a dataset."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from embodiswap.storage.dataset import ClipAttrs, Clip
from embodiswap.storage import video as vio


def clip_id_for(path: str | Path) -> str:
    """A clip id from the file or folder name: lower case, [a-z0-9_-] only."""
    stem = Path(path).stem if Path(path).is_file() else Path(path).name
    return "video-" + (re.sub(r"[^a-z0-9_-]+", "-", stem.lower()).strip("-") or "clip")


def _probe(path: Path) -> tuple[int, int, int, float]:
    """(width, height, frame count, fps) without decoding every frame."""
    if path.is_dir():
        files = vio.list_images(path)
        if not files:
            raise vio.SourceError(path, "folder has no images", "point --video at a video file or a folder of frames")
        h, w = vio.read_image(files[0]).shape[:2]
        return w, h, len(files), 30.0
    if path.suffix.lower() in vio.IMAGE_SUFFIXES:
        h, w = vio.read_image(path).shape[:2]
        return w, h, 1, 30.0
    import av

    try:
        with av.open(str(path)) as c:
            s = c.streams.video[0]
            fps = float(s.average_rate or 30.0)
            n = s.frames or int(round(float(c.duration or 0) / 1e6 * fps))
            w, h = vio.display_size(c)  # as shown: a phone's portrait video is stored turned
        return w, h, n, fps
    except (av.error.FFmpegError, IndexError, StopIteration) as exc:
        raise vio.SourceError(path, f"cannot read the video ({exc})", "check that the file is a complete video (re-copy or re-encode it)") from exc


def clip_entry(video: str, *, intrinsics: str | None, fov_deg: float | None, frames: str | None,
               size: tuple[int, int] | None, action: str, hand: str) -> dict[str, Any]:
    """The clip a video makes: its id, its source spec, and its attributes (from a probe)."""
    path = Path(video)
    if not path.exists():
        raise vio.SourceError(path, "video file does not exist", "check the path (--video PATH)")
    w0, h0, n0, fps0 = _probe(path)
    if path.is_dir() and size is None:  # image folders: every frame must have the first one's size
        from PIL import Image

        sizes = {}
        for f in vio.list_images(path):
            try:
                with Image.open(f) as im:
                    sizes.setdefault(im.size, f.name)
            except OSError as exc:
                raise vio.SourceError(f, f"image cannot be read ({exc})", "re-export the image as JPEG or PNG") from None
        if len(sizes) > 1:
            raise vio.SourceError(path, f"frames have different sizes ({', '.join(f'{w}x{h} ({n})' for (w, h), n in sizes.items())})",
                                  "pass --size WxH to resize them to one size")
    if frames is not None and re.fullmatch(r"\d+", str(frames)):
        frames = f"0:{frames}"
    sl = vio.parse_frames(frames)
    n = len(range(n0)[sl]) if sl is not None else n0
    if n == 0:
        raise vio.SourceError(path, f"frames {frames!r} select no frame of its {n0}",
                              f"choose START:STOP with START < STOP <= {n0}, e.g. --frame-range 0:{min(n0, 30)}")
    if fov_deg is not None and not (math.isfinite(fov_deg) and 1.0 <= fov_deg <= 179.0):
        raise vio.SourceError(None, f"field of view {fov_deg} degrees is out of range", "give --fov-deg between 1 and 179")
    step = (sl.step or 1) if sl is not None else 1
    W, H = size or (w0, h0)
    # An intrinsics file without its own image size is taken to be for the video's native size.
    K = vio.read_intrinsics(intrinsics, width=W, height=H, fov_deg=fov_deg if (intrinsics or fov_deg) else 90.0,
                            source_size=(w0, h0))
    source = {"kind": "video", "path": str(path.resolve()), "intrinsics": str(Path(intrinsics).resolve()) if intrinsics else None,
              "fov_deg": fov_deg, "frames": frames, "size": [W, H] if size else None, "source_size": [w0, h0],
              "action": action, "hand": hand}
    attrs = ClipAttrs(source=f"video:{path.name}", action=action, hand=hand if hand != "auto" else "right",
                      fps=fps0 / step, K=np.asarray(K).tolist(), size=(W, H), num_frames=max(n, 1),
                      extra={"hand_requested": hand, "intrinsics": "file" if intrinsics else f"fov {fov_deg or 90.0} deg"})
    return {"clip_id": clip_id_for(path), "source": source, "attrs": attrs.model_dump(mode="json")}


DEFAULT_CHUNK_FRAMES = 8
"""Frames decoded and written at a time when the caller does not say (`pipeline.chunk_frames`)."""


class _FrameCount(Exception):
    """The video decoded to another number of frames than the clip expected (`count` decoded)."""

    def __init__(self, count: int) -> None:
        super().__init__(count)
        self.count = count


def stream_rgb(clip: Clip, frames, num_frames: int, chunk_frames: int = DEFAULT_CHUNK_FRAMES,
               attrs=None) -> tuple[int, int, int]:
    """Write decoded frames into `source/rgb` chunk by chunk, never holding the clip.

    Args:
        clip: the clip to write.
        frames: an iterator of (H, W, 3) uint8 frames.
        num_frames: how many frames it is expected to give (the clip's T while writing).
        chunk_frames: frames appended at a time.
        attrs: called with (W, H) before anything is written; returns more clip attributes to
            set with the size and T (K for that size, fps).

    Returns:
        (T, H, W) written.

    Raises:
        _FrameCount: the iterator gave another number of frames (all of them were read; the
            old `source/rgb`, if any, is untouched). Whatever the iterator raises.
    """
    it = iter(frames)
    first = next(it, None)
    if first is None:
        raise _FrameCount(0)
    H, W = first.shape[:2]
    extra = attrs(W, H) if attrs is not None else {}
    clip.update_attrs(size=[W, H], num_frames=int(num_frames), **extra)
    count = 1
    with clip.array_writer("source/rgb", (num_frames, H, W, 3), np.uint8) as w:
        batch = [first]
        for frame in it:
            count += 1
            if count > num_frames:  # more frames than expected: count them all, write nothing
                count += sum(1 for _ in it)
                raise _FrameCount(count)
            batch.append(frame)
            if len(batch) >= chunk_frames:
                w.append(np.stack(batch))
                batch = []
        if count != num_frames:
            raise _FrameCount(count)
        if batch:
            w.append(np.stack(batch))
    return num_frames, H, W


def write_clip_arrays(clip: Clip, source: dict[str, Any], chunk_frames: int = DEFAULT_CHUNK_FRAMES) -> None:
    """Decode the video (from a seek to its first frame) and write `source/rgb` chunk by chunk;
    the clip's size, K and frame count follow the frames."""
    sl = vio.parse_frames(source.get("frames"))
    size = tuple(source["size"]) if source.get("size") else None
    src_size = tuple(source["source_size"]) if source.get("source_size") else None
    fps_box: dict = {}

    def attrs(W: int, H: int) -> dict:
        K = vio.read_intrinsics(source.get("intrinsics"), width=W, height=H,
                                fov_deg=source.get("fov_deg") or (None if source.get("intrinsics") else 90.0), source_size=src_size)
        return {"K": np.asarray(K).tolist(), "fps": float(fps_box["fps"])}

    expected = int(clip.info.num_frames)
    for _ in range(2):
        fps, frames = vio.iter_video(source["path"], sl, size)
        fps_box["fps"] = fps
        try:
            stream_rgb(clip, frames, expected, chunk_frames, attrs)
            return
        except _FrameCount as exc:
            # The probe's frame count can differ from what decodes (a short last GOP): the frames
            # decide, so the clip is decoded again with the count it has
            if exc.count == 0:
                raise vio.SourceError(source["path"], f"no frames selected ({sl})", "choose a frames range inside the clip") from None
            expected = exc.count
    raise vio.SourceError(source["path"], "decodes to a different number of frames each time", "re-encode the video")


# ----------------------------------------------------------------------------- frame ranges of long videos
#
# A "range" clip is frames start..stop of a long video (or of a folder of extracted frames), as
# the EPIC-KITCHENS and manifest sources make them: many clips per video, each decoded by a seek.
# Its source spec (JSON, the ingest step's input):
#   {"kind": "range", "layout": "video" | "frames", "path": file or folder, "start": 0-based,
#    "stop": exclusive, "frame_name": "frame_{:010d}.jpg" (frames layout), "frame_base": 1,
#    "size": [W, H] | None, "fps": float | None, "K": 3x3 at "K_size" [W, H] (scaled to the frames),
#    "error": None | {"problem": why this clip cannot be made, "fix": what to do}}

SPARSE_DIGEST_BYTES = 1 << 20


def sparse_digest(path: str | Path) -> str:
    """sha256 of a big file's size, first and last MiB (a 30-minute video is never read whole)."""
    import hashlib

    p = Path(path)
    n = p.stat().st_size
    h = hashlib.sha256(f"{p.name}:{n};".encode())
    with open(p, "rb") as fh:
        h.update(fh.read(SPARSE_DIGEST_BYTES))
        if n > SPARSE_DIGEST_BYTES:
            fh.seek(max(SPARSE_DIGEST_BYTES, n - SPARSE_DIGEST_BYTES))
            h.update(fh.read())
    return h.hexdigest()[:24]


def range_frame_files(source: dict[str, Any]) -> list[Path]:
    """The frame files of a frames-layout range clip, in order (its own list, or from the name pattern)."""
    if source.get("frame_files"):
        return [Path(f) for f in source["frame_files"]]
    base = int(source.get("frame_base", 1))
    name = source.get("frame_name", "frame_{:010d}.jpg")
    folder = Path(source["path"])
    return [folder / name.format(i + base) for i in range(int(source["start"]), int(source["stop"]))]


def range_digest(source: dict[str, Any]) -> str:
    """The content part of a range clip's hash: the video's sparse digest, or the range's frame files."""
    import hashlib

    if source.get("error"):
        return "error"
    if source["layout"] == "video":
        return sparse_digest(source["path"])
    h = hashlib.sha256()
    for f in range_frame_files(source):
        h.update(f.name.encode())
        h.update(f.read_bytes() if f.is_file() else b"<missing>")
    return h.hexdigest()[:24]


def probe_source(path: str | Path, *, folder_first: Path | None = None) -> tuple[int, int, int, float]:
    """(width, height, frame count, fps) of a video, or of a frames folder from its first frame
    (count: the folder's image count; fps 0: unknown)."""
    path = Path(path)
    if path.is_dir():
        first = folder_first if folder_first is not None and folder_first.is_file() else None
        files = None
        if first is None:
            files = vio.list_images(path)
            if not files:
                raise vio.SourceError(path, "frames folder has no images", "extract the video's frames into it, or use the videos/ layout")
            first = files[0]
        h, w = vio.read_image(first).shape[:2]
        count = len(files) if files is not None else sum(1 for f in path.iterdir() if f.suffix.lower() in vio.IMAGE_SUFFIXES)
        return w, h, count, 0.0
    return _probe(path)


def range_entry(clip_id: str, *, layout: str, path: str | Path, start: int, stop: int, action: str, hand: str,
                source_name: str, fps: float | None, K: np.ndarray, K_size: tuple[int, int],
                size: tuple[int, int] | None, source_size: tuple[int, int], extra: dict[str, Any],
                frame_name: str = "frame_{:010d}.jpg", frame_base: int = 1) -> dict[str, Any]:
    """The entry of a range clip: id, source spec and attributes (size and K follow `size`)."""
    W, H = size or source_size
    K_frames = vio.scale_intrinsics(np.asarray(K, dtype=np.float64), tuple(K_size), (W, H)) if tuple(K_size) != (W, H) else np.asarray(K, dtype=np.float64)
    source = {"kind": "range", "layout": layout, "path": str(Path(path).resolve()), "start": int(start), "stop": int(stop),
              "size": [W, H] if size else None, "fps": fps, "K": np.asarray(K).tolist(), "K_size": list(K_size),
              "action": action, "hand": hand, "error": None}
    if layout == "frames":
        source |= {"frame_name": frame_name, "frame_base": frame_base}
    attrs = ClipAttrs(source=source_name, action=action, hand=hand, fps=float(fps or 30.0), K=K_frames.tolist(), size=(W, H),
                      num_frames=int(stop - start), extra={"hand_requested": hand, **extra})
    return {"clip_id": clip_id, "source": source, "attrs": attrs.model_dump(mode="json")}


def error_entry(clip_id: str, problem: str, fix: str, *, action: str, hand: str, source_name: str,
                extra: dict[str, Any]) -> dict[str, Any]:
    """A clip that cannot be made (missing video, bad row, ...): its ingest step fails with the
    problem and its fix, recorded on the clip, and the other clips go on."""
    message = f"{problem}. Fix: {fix}"
    attrs = ClipAttrs(source=source_name, action=action if action else "place", hand=hand if hand in ("left", "right") else "right",
                      fps=30.0, K=np.eye(3).tolist(), size=(1, 1), num_frames=1, extra={"source_error": message, **extra})
    return {"clip_id": clip_id, "source": {"kind": "range", "error": {"problem": problem, "fix": fix}},
            "attrs": attrs.model_dump(mode="json")}


def write_range_arrays(clip: Clip, source: dict[str, Any], chunk_frames: int = DEFAULT_CHUNK_FRAMES) -> dict[str, Any]:
    """Decode only the clip's frames (a seek) and write `source/rgb` chunk by chunk; returns what it cost.

    Raises:
        SourceError: the clip's recorded source error, or what decoding found (missing file,
            a range past the video's end, an unreadable frame).
    """
    if source.get("error"):
        raise vio.SourceError(None, source["error"]["problem"], source["error"]["fix"])
    size = tuple(source["size"]) if source.get("size") else None
    files = range_frame_files(source) if source["layout"] == "frames" else None
    start, stop = int(source["start"]), int(source["stop"])
    stats: dict = {}
    frames = vio.iter_frame_range(source["path"], start, stop, size, frame_files=files, folder_fps=source.get("fps"), stats=stats)

    def attrs(W: int, H: int) -> dict:
        K = vio.scale_intrinsics(np.asarray(source["K"], dtype=np.float64), tuple(source["K_size"]), (W, H))
        return {"K": K.tolist(), "fps": float(source.get("fps") or stats["fps"])}

    try:  # the range's frames are exactly stop - start, or the reader raises
        stream_rgb(clip, frames, stop - start, chunk_frames, attrs)
    except _FrameCount as exc:  # pragma: no cover - iter_frame_range gives stop - start frames or raises
        raise vio.SourceError(source["path"], f"frames {start}..{stop - 1} decoded to {exc.count} frames", "re-encode the video") from None
    return {"ingest_decoded_frames": stats["decoded"]}
