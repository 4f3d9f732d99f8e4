"""A video file, a folder of images or a single image as one clip of a dataset."""

from __future__ import annotations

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
            return s.codec_context.width, s.codec_context.height, n, fps
    except (av.error.FFmpegError, IndexError) as exc:
        raise vio.SourceError(path, f"cannot read the video ({exc})", "check that the file is a complete video (re-copy or re-encode it)") from exc


def clip_entry(video: str, *, intrinsics: str | None, fov_deg: float | None, frames: str | None,
               size: tuple[int, int] | None, action: str, hand: str) -> dict[str, Any]:
    """The clip a video makes: its id, its source spec, and its attributes (from a probe)."""
    path = Path(video)
    if not path.exists():
        raise vio.SourceError(path, "video file does not exist", "check the path (--video PATH)")
    w0, h0, n0, fps0 = _probe(path)
    if frames is not None and re.fullmatch(r"\d+", str(frames)):
        frames = f"0:{frames}"
    sl = vio.parse_frames(frames)
    n = len(range(n0)[sl]) if sl is not None else n0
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


def write_clip_arrays(clip: Clip, source: dict[str, Any]) -> None:
    """Decode the video and write `source/rgb`; the clip's size, K and frame count follow the frames."""
    sl = vio.parse_frames(source.get("frames"))
    size = tuple(source["size"]) if source.get("size") else None
    rgb, fps = vio.read_video(source["path"], sl, size)
    T, H, W = rgb.shape[:3]
    src_size = tuple(source["source_size"]) if source.get("source_size") else None
    K = vio.read_intrinsics(source.get("intrinsics"), width=W, height=H,
                            fov_deg=source.get("fov_deg") or (None if source.get("intrinsics") else 90.0), source_size=src_size)
    # The probe's frame count can differ from what decodes (a short last GOP): the frames decide.
    clip.update_attrs(K=np.asarray(K).tolist(), size=[W, H], num_frames=int(T), fps=float(fps))
    clip.write_array("source/rgb", rgb)
