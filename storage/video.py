"""Video and image-folder clips in and out, and camera intrinsics files.

Reading: `read_video` decodes an mp4 (or anything PyAV/ffmpeg reads), a directory of images or a
single image into `(T, H, W, 3)` uint8 RGB; `read_intrinsics` reads K from a JSON file or makes
a pinhole from a field of view; `scale_intrinsics` follows a resize. Writing: `write_video`
encodes H.264 with the libx264 inside PyAV's wheel.

Every failure is a `SourceError` naming the file, what is wrong and the fix, so the pipeline can
record it on the clip and go on with the others.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


class SourceError(ValueError):
    """A clip's input (video, image folder, intrinsics) cannot be used as given."""

    def __init__(self, path: str | Path | None, problem: str, fix: str) -> None:
        self.path, self.problem, self.fix = (str(path) if path is not None else None), problem, fix
        where = f"{self.path}: " if self.path else ""
        super().__init__(f"{where}{problem}. Fix: {fix}")


# ----------------------------------------------------------------------------- specs


def parse_frames(spec: str | None) -> slice | None:
    """Parse a frames spec "START:STOP[:STEP]" (Python slice rules, parts may be empty).

    Examples: "0:30", "10:", ":60:2", "::3". None or "" means every frame.
    """
    if spec is None or spec.strip() in ("", ":"):
        return None
    parts = spec.strip().split(":")
    if len(parts) not in (2, 3):
        raise SourceError(None, f"frames spec {spec!r} is not START:STOP[:STEP]", "write e.g. --frame-range 0:30 or 0:120:4")
    try:
        values = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise SourceError(None, f"frames spec {spec!r} has a part that is not an integer", "write e.g. --frame-range 0:30:2") from None
    if len(values) == 3 and values[2] is not None and values[2] <= 0:
        raise SourceError(None, f"frames spec {spec!r} has step {values[2]}", "use a positive step")
    if any(v is not None and v < 0 for v in values[:2]):
        raise SourceError(None, f"frames spec {spec!r} has a negative bound", "count frames from 0")
    return slice(*values)


def parse_size(spec: str | None) -> tuple[int, int] | None:
    """Parse "WxH" (e.g. "640x480") into (width, height); None or "" keeps the source size."""
    if spec is None or not spec.strip():
        return None
    try:
        w, h = (int(v) for v in spec.lower().split("x"))
    except ValueError:
        raise SourceError(None, f"size {spec!r} is not WIDTHxHEIGHT", "write e.g. --size 640x360") from None
    if w <= 0 or h <= 0:
        raise SourceError(None, f"size {spec!r} is not positive", "write e.g. --size 640x360")
    return w, h


# ----------------------------------------------------------------------------- reading


def _quarter_turns(frame) -> int:
    """Counter-clockwise quarter turns (0-3) of a PyAV frame's display matrix (`VideoFrame.rotation`)."""
    return int(round(float(getattr(frame, "rotation", 0) or 0) / 90.0)) % 4


def upright(frame) -> np.ndarray:
    """A decoded PyAV frame as RGB the way a player shows it: turned by the rotation in its
    container's display matrix (`VideoFrame.rotation`, degrees counter-clockwise). Phones
    store a portrait video as landscape frames with a 90-degree display matrix; taken as
    decoded, its frames (and the hand, the forearm and the intrinsics with them) would lie on
    their side. Flips in the matrix are rare in video and are not applied."""
    rgb = frame.to_ndarray(format="rgb24")
    k = _quarter_turns(frame)
    return np.ascontiguousarray(np.rot90(rgb, k)) if k else rgb


def display_size(container) -> tuple[int, int]:
    """(width, height) of an open PyAV container's first video frame as shown (`upright`)."""
    frame = next(container.decode(video=0))
    k, w, h = _quarter_turns(frame), frame.width, frame.height
    return (h, w) if k % 2 else (w, h)


def _resize(frame: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    if size is None or (frame.shape[1], frame.shape[0]) == tuple(size):
        return frame
    shrink = size[0] < frame.shape[1]
    return cv2.resize(frame, tuple(size), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def read_image(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """One image file as (H, W, 3) uint8 RGB, resized to `size` = (W, H) if given."""
    path = Path(path)
    if not path.is_file():
        raise SourceError(path, "image file does not exist", "check the path")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise SourceError(path, "image cannot be decoded (not an image, or a truncated file)", "re-export the image as JPEG or PNG")
    return _resize(np.ascontiguousarray(bgr[:, :, ::-1]), size)


def list_images(directory: str | Path) -> list[Path]:
    """The image files of a folder, sorted by name (frame order)."""
    directory = Path(directory)
    return sorted(p for p in directory.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def read_video(
    path: str | Path,
    frames: slice | None = None,
    size: tuple[int, int] | None = None,
    *,
    folder_fps: float = 30.0,
) -> tuple[np.ndarray, float]:
    """Decode a clip into RGB frames (all in memory; `iter_video` streams them).

    Args:
        path: a video file (mp4, mov, mkv, ...: whatever PyAV reads), a directory of images
            (a clip in name order) or a single image (a one-frame clip).
        frames: which frames to keep (`parse_frames("0:30:2")`); None keeps all.
        size: (width, height) to resize to; None keeps the source size.
        folder_fps: frame rate given to a directory of images or a single image.

    Returns:
        rgb: (T, H, W, 3) uint8.
        fps: frames per second of the returned frames (the source rate divided by the step).

    Raises:
        SourceError: missing file, unreadable or truncated video, no frames selected.
    """
    fps, it = iter_video(path, frames, size, folder_fps=folder_fps)
    return np.stack(list(it)), fps


def iter_video(
    path: str | Path,
    frames: slice | None = None,
    size: tuple[int, int] | None = None,
    *,
    folder_fps: float = 30.0,
):
    """The frames `read_video` returns, one (H, W, 3) uint8 RGB frame at a time.

    A video with a start frame is seeked to the keyframe at or before it and decoded from
    there, so only the clip's frames (and one group of pictures before them) are decoded.

    Returns:
        (fps, iterator of frames): the frame rate of the returned frames, and the frames. The
        iterator raises `SourceError` where `read_video` would (no frames selected, frames of
        different sizes without ``size``, a truncated video).

    Raises:
        SourceError: missing file, unreadable video.
    """
    path = Path(path)
    step = (frames.step or 1) if frames is not None else 1
    if not path.exists():
        raise SourceError(path, "video file does not exist", "check the path (--video PATH)")
    if path.is_dir():
        files = list_images(path)
        if not files:
            raise SourceError(path, f"folder has no images ({', '.join(IMAGE_SUFFIXES)})", "point --video at a video file or a folder of frames")
        files = files[frames] if frames is not None else files
        raw = (read_image(f) for f in files)
        fps = folder_fps / step
    elif path.suffix.lower() in IMAGE_SUFFIXES:
        raw = iter([read_image(path)] if frames is None or list(range(1))[frames] else [])
        fps = folder_fps
    else:
        fps, raw = _open_av(path, frames)

    def frames_out():
        first = None
        for f in raw:
            if first is None:
                first = f.shape
            elif f.shape != first and size is None:
                raise SourceError(path, f"frames have different sizes [{first}, {f.shape}]", "pass --size WxH to resize them to one size")
            yield _resize(f, size)
        if first is None:
            raise SourceError(path, f"no frames selected ({frames})", "choose a frames range inside the clip")

    return float(fps), frames_out()


def _open_av(path: Path, frames: slice | None):
    """(fps of the kept frames, generator of the kept frames) of a video file."""
    import av

    try:
        with av.open(str(path)) as probe:
            if not probe.streams.video:
                raise SourceError(path, "has no video stream", "point --video at a file with a video track")
            s = probe.streams.video[0]
            rate = float(s.average_rate or s.guessed_rate or 30.0)
    except (av.error.FFmpegError, OSError) as exc:
        raise SourceError(
            path,
            f"cannot be opened as a video ({exc}); the file is damaged, truncated (an incomplete download or copy) or not a video",
            "re-download or re-copy the file, or re-encode it with ffmpeg",
        ) from exc
    step = (frames.step or 1) if frames is not None else 1
    return rate / step, _decode_av(path, frames)


def _decode_av(path: Path, frames: slice | None):
    """The kept frames of a video, decoded one by one (from a seek to the start frame's keyframe)."""
    import av

    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise SourceError(
            path,
            f"cannot be opened as a video ({exc}); the file is damaged, truncated (an incomplete download or copy) or not a video",
            "re-download or re-copy the file, or re-encode it with ffmpeg",
        ) from exc
    with container:
        if not container.streams.video:
            raise SourceError(path, "has no video stream", "point --video at a file with a video track")
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        rate = stream.average_rate or stream.guessed_rate
        expected = stream.frames or None
        start = (frames.start or 0) if frames is not None else 0
        stop = frames.stop if frames is not None else None
        step = (frames.step or 1) if frames is not None else 1
        tb, t0 = stream.time_base, stream.start_time or 0
        # a start frame: seek to the keyframe at or before it and count frames by their time
        # stamps from there (from the file's start, frames are counted as they decode)
        seek = start > 0 and rate is not None and tb is not None
        if seek:
            container.seek(t0 + int(math.floor(start / rate / tb)), stream=stream, backward=True, any_frame=False)
        index = -1
        try:
            for frame in container.decode(stream):
                if seek:
                    if frame.pts is None:
                        continue
                    index = int(round(float((frame.pts - t0) * tb * rate)))
                else:
                    index += 1
                if stop is not None and index >= stop:
                    break
                if index >= start and (index - start) % step == 0:
                    yield upright(frame)
        except av.error.FFmpegError as exc:
            raise SourceError(path, f"decoding failed after frame {index} ({exc}); the file is damaged or truncated", "re-download or re-encode the video") from exc
    decoded = index + 1
    wanted_end = expected if stop is None else min(stop, expected or stop)
    # a truncated mp4 often decodes "cleanly" but stops early: compare with the header's count
    if expected is not None and decoded < wanted_end and (stop is None or decoded < stop):
        raise SourceError(
            path,
            f"the header says {expected} frames but only {decoded} decode; the file is truncated or damaged",
            "re-download or re-encode the video, or select frames before the damage with --frame-range 0:N (or --frames N)",
        )


# ----------------------------------------------------------------------------- frame ranges


@dataclass(frozen=True)
class FrameRange:
    """Frames `start`..`stop` (0-based, stop exclusive) of a video or a frames folder.

    Attributes:
        rgb: (T, H, W, 3) uint8 RGB, T = stop - start, resized when a size was asked for.
        fps: frame rate of the source, frames per second.
        source_size: (W, H) of the frames before any resize, pixels.
        decoded: how many frames were decoded to get them (a seek lands on the keyframe before
            `start`, so this is about `stop - start` plus one group of pictures, not `stop`).
    """

    rgb: np.ndarray
    fps: float
    source_size: tuple[int, int]
    decoded: int


def read_frame_range(
    path: str | Path,
    start: int,
    stop: int,
    size: tuple[int, int] | None = None,
    *,
    frame_files: Sequence[str | Path] | None = None,
    folder_fps: float | None = None,
) -> FrameRange:
    """Decode only the frames `start`..`stop` (0-based, stop exclusive) of a long video.

    A video file is seeked to the keyframe at or before `start` and decoded forward until
    `stop`, so a few seconds out of a 30-minute EPIC-KITCHENS video cost a few seconds of
    decoding, never a pass over the whole file. A folder of frames reads only the files of the
    range (`frame_files`, or the folder's images in name order).

    Args:
        path: a video file or a folder of frame images.
        start: first frame, 0-based.
        stop: one past the last frame.
        size: (width, height) to resize every frame to as it is decoded; None keeps the source size.
        frame_files: for a folder, the files of frames `start`..`stop` in order (e.g. EPIC's
            `frame_0000000001.jpg` names); None lists the folder.
        folder_fps: frame rate of a folder of frames (a folder does not know its own).

    Returns:
        The frames and what decoding them cost (`FrameRange`).

    Raises:
        SourceError: missing file, an empty or negative range, a range past the video's end
            (the message gives the video's frame count), an unreadable video or frame.
    """
    stats: dict = {}
    rgb = np.stack(list(iter_frame_range(path, start, stop, size, frame_files=frame_files, folder_fps=folder_fps, stats=stats)))
    return FrameRange(rgb=rgb, fps=stats["fps"], source_size=stats["source_size"], decoded=stats["decoded"])


def iter_frame_range(
    path: str | Path,
    start: int,
    stop: int,
    size: tuple[int, int] | None = None,
    *,
    frame_files: Sequence[str | Path] | None = None,
    folder_fps: float | None = None,
    stats: dict | None = None,
):
    """`read_frame_range`'s frames one at a time (a generator): the clip is never whole in memory.

    ``stats`` (a dict) receives ``fps``, ``source_size`` and ``decoded`` (see `FrameRange`) as
    they become known; all three are there once the generator is exhausted. Raises what
    `read_frame_range` raises, as the frames are read.
    """
    path = Path(path)
    stats = {} if stats is None else stats
    if stop <= start or start < 0:
        raise SourceError(path, f"frame range {start}..{stop} is empty or negative", "give a start frame before the stop frame, counted from 0")
    if not path.exists():
        raise SourceError(path, "video file or frames folder does not exist", "check the dataset root and the video id")
    if path.is_dir():
        yield from _read_folder_range(path, start, stop, size, frame_files, folder_fps, stats)
    else:
        yield from _decode_av_range(path, start, stop, size, stats)


def _read_folder_range(path: Path, start: int, stop: int, size, frame_files, folder_fps, stats: dict):
    if folder_fps is None:
        raise SourceError(path, "a folder of frames has no frame rate of its own", "give the frame rate (EPIC: --video-info EPIC_100_video_info.csv)")
    if frame_files is None:
        files = list_images(path)
        if stop > len(files):
            raise SourceError(path, f"frames {start}..{stop - 1} asked for, but the folder has only {len(files)} frames",
                              "check the clip's frame range against the folder")
        frame_files = files[start:stop]
    stats["fps"] = float(folder_fps)
    first = None
    for n, f in enumerate(frame_files):
        f = Path(f)
        if not f.is_file():
            raise SourceError(f, f"frame file is missing (frames {start}..{stop - 1} of {path.name} asked for; "
                              "a row past the end of the video, or an incomplete extraction)",
                              "check the clip's frame range, or extract the frames again")
        frame = read_image(f)
        if first is None:
            first = frame.shape
            stats["source_size"] = (int(frame.shape[1]), int(frame.shape[0]))
        elif size is None and frame.shape != first:
            raise SourceError(path, "the frames have different sizes", "give a frame size (--size WxH)")
        stats["decoded"] = n + 1
        yield _resize(frame, size)


def _decode_av_range(path: Path, start: int, stop: int, size, stats: dict):
    import av

    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise SourceError(path, f"cannot be opened as a video ({exc}); damaged, truncated or not a video",
                          "re-download or re-copy the file, or re-encode it with ffmpeg") from exc
    with container:
        if not container.streams.video:
            raise SourceError(path, "has no video stream", "point at a file with a video track")
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        rate = stream.average_rate or stream.guessed_rate
        if not rate:
            raise SourceError(path, "the video does not say its frame rate", "re-encode it with a constant frame rate")
        tb = stream.time_base
        t0 = stream.start_time or 0
        source_size = (stream.codec_context.width, stream.codec_context.height)
        stats.update(fps=float(rate), source_size=source_size, decoded=0)
        total = stream.frames or (int(round(float(stream.duration * tb) * float(rate))) if stream.duration else None)
        if total and start >= total:
            raise SourceError(path, f"frames {start}..{stop - 1} asked for, but the video has {total} frames "
                              f"({total / float(rate):.2f} s at {float(rate):.3f} fps)", "check the row's frame range against the video")
        # seek by time to the keyframe at or before `start` (backward), then decode forward
        target = t0 + int(math.floor(start / rate / tb))
        if start > 0:
            container.seek(target, stream=stream, backward=True, any_frame=False)
        kept = 0
        try:
            for frame in container.decode(stream):
                stats["decoded"] += 1
                if frame.pts is None:
                    continue
                index = int(round(float((frame.pts - t0) * tb * rate)))
                if index < start:
                    continue
                if index >= stop:
                    break
                kept += 1
                image = upright(frame)
                if kept == 1:  # the size as shown (a display rotation turns it)
                    stats["source_size"] = (int(image.shape[1]), int(image.shape[0]))
                yield _resize(image, size)
        except av.error.FFmpegError as exc:
            raise SourceError(path, f"decoding failed near frame {start + kept} ({exc}); the file is damaged or truncated",
                              "re-download or re-encode the video") from exc
    if kept < stop - start:
        have = start + kept
        raise SourceError(path, f"frames {start}..{stop - 1} asked for, but the video ends at frame {have - 1 if have else 0} "
                          f"({total or have} frames)", "check the row's frame range against the video (a row past its end)")


# ----------------------------------------------------------------------------- intrinsics


def pinhole_from_fov(width: int, height: int, fov_deg: float, *, axis: str = "horizontal") -> np.ndarray:
    """K of a centred pinhole with square pixels whose field of view along `axis` is `fov_deg`."""
    if not 1.0 < fov_deg < 179.0:
        raise SourceError(None, f"field of view {fov_deg} degrees is out of range", "give --fov-deg between 1 and 179")
    extent = width if axis == "horizontal" else height
    f = 0.5 * extent / math.tan(math.radians(fov_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def scale_intrinsics(K: np.ndarray, from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """K after resizing the image from (W, H) to (W', H') (pixel centres at integer coordinates)."""
    sx, sy = to_size[0] / from_size[0], to_size[1] / from_size[1]
    K = np.asarray(K, dtype=np.float64).copy()
    K[0, 0] *= sx
    K[1, 1] *= sy
    K[0, 1] *= sx
    # centres: (c + 0.5) * s - 0.5 keeps the pixel-centre convention exact
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K


def _K_from_mapping(d: dict) -> tuple[np.ndarray, tuple[int, int] | None]:
    size = None
    for wk, hk in (("width", "height"), ("image_width", "image_height"), ("w", "h")):
        if wk in d and hk in d:
            size = (int(d[wk]), int(d[hk]))
    if "K" in d or "camera_matrix" in d or ("intrinsics" in d and isinstance(d["intrinsics"], list)):
        K = np.asarray(d.get("K", d.get("camera_matrix", d.get("intrinsics"))), dtype=np.float64)
        if K.shape == (9,):
            K = K.reshape(3, 3)
        if K.shape == (4,):
            K = np.array([[K[0], 0, K[2]], [0, K[1], K[3]], [0, 0, 1.0]])
        if K.shape != (3, 3):
            raise KeyError(f"K has shape {K.shape}, not 3x3")
        return K, size
    keys = ("fx", "fy", "cx", "cy")
    if all(k in d for k in keys):
        fx, fy, cx, cy = (float(d[k]) for k in keys)
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), size
    raise KeyError("no fx/fy/cx/cy or K")


def read_intrinsics(
    path: str | Path | None,
    *,
    width: int,
    height: int,
    fov_deg: float | None = None,
    camera: str = "left",
    source_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Camera intrinsics K (3, 3) in pixels for frames of `width` x `height`.

    Reads a JSON file with `fx, fy, cx, cy` at the top level or under a camera name (the
    "left"/"right" files of ../shared/data/camera/), or a 3x3 `K` / `camera_matrix`, with an
    optional `width`/`height` of the image it was calibrated at. Without a file, a centred
    pinhole with horizontal field of view `fov_deg` is made.

    Args:
        path: the JSON file, or None to use `fov_deg`.
        width, height: size of the frames K is for (after any resize).
        fov_deg: horizontal field of view for the pinhole fallback.
        camera: which camera of a multi-camera file ("left" or "right").
        source_size: (W, H) the file's K was calibrated at, when the file does not say and the
            frames were resized from that size; K is scaled to (width, height).

    Raises:
        SourceError: missing or unreadable file, no K in it, or a K that does not fit the frame
            size (principal point outside the image, or a different aspect ratio).
    """
    if path is None:
        if fov_deg is None:
            raise SourceError(None, "no camera intrinsics given", "pass --intrinsics FILE.json or --fov-deg F (e.g. 90 for a GoPro in linear mode)")
        return pinhole_from_fov(width, height, fov_deg)
    path = Path(path)
    if not path.is_file():
        raise SourceError(path, "intrinsics file does not exist", "check the path, or use --fov-deg F instead")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SourceError(path, f"intrinsics file is not valid JSON ({exc})", "write {\"fx\":..,\"fy\":..,\"cx\":..,\"cy\":..}") from exc
    if isinstance(data, dict) and camera in data and isinstance(data[camera], dict):
        data = data[camera]
    try:
        K, file_size = _K_from_mapping(data if isinstance(data, dict) else {"K": data})
    except (KeyError, ValueError, TypeError) as exc:
        raise SourceError(path, f"no camera matrix found ({exc})", "give fx, fy, cx, cy (pixels) or a 3x3 K, optionally under a camera name such as \"left\"") from exc
    calibrated = file_size or source_size
    if calibrated is not None and calibrated != (width, height):
        if abs(calibrated[0] / calibrated[1] - width / height) > 0.01:
            raise SourceError(
                path,
                f"intrinsics are for {calibrated[0]}x{calibrated[1]} but the frames are {width}x{height} (a different aspect ratio)",
                "use the intrinsics of this camera, or resize with --size to the same aspect ratio",
            )
        K = scale_intrinsics(K, calibrated, (width, height))
    check_intrinsics(K, width, height, path=path)
    return K


def check_intrinsics(K: np.ndarray, width: int, height: int, *, path: str | Path | None = None) -> None:
    """Raise `SourceError` unless K plausibly belongs to frames of `width` x `height`.

    The principal point must lie inside the image and near its centre (within 25% of the size);
    a K calibrated for another resolution fails here.
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    fix = "use the intrinsics file of this camera at this resolution, or --fov-deg F"
    if not (np.isfinite(K).all() and fx > 0 and fy > 0):
        raise SourceError(path, f"focal lengths fx={fx:g}, fy={fy:g} are not positive", fix)
    if not (0 <= cx < width and 0 <= cy < height):
        raise SourceError(path, f"principal point ({cx:g}, {cy:g}) is outside the {width}x{height} frames", fix)
    if abs(cx - width / 2) > 0.25 * width or abs(cy - height / 2) > 0.25 * height:
        raise SourceError(
            path,
            f"principal point ({cx:g}, {cy:g}) is far from the centre of the {width}x{height} frames; "
            "these intrinsics are probably for another resolution",
            fix,
        )
    if not 0.5 < fx / fy < 2.0:
        raise SourceError(path, f"pixel aspect fx/fy = {fx / fy:.2f} is implausible", fix)


# ----------------------------------------------------------------------------- writing


def write_video(path: str | Path, frames: np.ndarray | Sequence[np.ndarray], fps: float, *, crf: int = 20) -> Path:
    """Encode RGB frames (T, H, W, 3) uint8 as H.264 (yuv420p) mp4 with PyAV's libx264.

    Odd widths or heights are padded by one black pixel (yuv420p needs even sizes).
    """
    import av
    from fractions import Fraction

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"write_video needs (T, H, W, 3) uint8 frames, got {frames.shape} {frames.dtype}")
    T, H, W, _ = frames.shape
    pad_h, pad_w = H % 2, W % 2
    rate = Fraction(fps).limit_denominator(1001)
    # faststart puts the index first, so a partly copied file still plays up to the cut
    with av.open(str(path), mode="w", options={"movflags": "+faststart"}) as container:
        stream = container.add_stream("libx264", rate=rate)
        stream.width, stream.height = W + pad_w, H + pad_h
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": str(crf), "preset": "veryfast"}
        for frame in frames:
            if pad_h or pad_w:
                frame = np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)))
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path
