"""ingest: bring a clip's frames (and the source's ground truth, if any) into the dataset.

Sources: `synthetic` (the procedural human, exact ground truth), `video` (an mp4 or a folder
of images with intrinsics) and `dataset` (a clip already in the store, e.g. made by
`embodiswap synth`; ingest then only checks that its frames read back).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from embodiswap.tasks.base import StepContext, canonical_hash, make_task

STEP = "ingest"
VERSION = "1"
UPSTREAM: tuple[str, ...] = ()
OUTPUTS = ""  # ingest owns source/ and annotations/, which it writes whole (never deleted first)


def settings_of(settings) -> dict:
    return {}


def file_digest(path: str | Path) -> str:
    """sha256 of a file or, for a folder of images, of its image files in name order."""
    p = Path(path)
    files = sorted(f for f in p.iterdir() if f.is_file()) if p.is_dir() else [p]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()[:24]


def source_hash(source: dict[str, Any], clip_attrs: dict | None = None) -> str:
    """The clip's content hash, known before anything is decoded or rendered.

    Synthetic clips are a deterministic function of their spec; videos are their file bytes
    plus how they are decoded; a clip already in the dataset carries the hash it was written with.
    """
    kind = source["kind"]
    if kind == "synthetic":
        from embodiswap.storage.sources import synthetic

        return canonical_hash({"spec": source, "generator": getattr(synthetic, "GENERATOR_VERSION", "1")})
    if kind == "video":
        files = {"video": file_digest(source["path"])}
        if source.get("intrinsics"):
            files["intrinsics"] = file_digest(source["intrinsics"])
        return canonical_hash({"spec": {k: v for k, v in source.items() if k not in ("path", "intrinsics")}, **files})
    if kind == "range":  # frames start..stop of a long video (EPIC-KITCHENS, a manifest): never hashed whole
        from embodiswap.storage.sources import video_source

        return canonical_hash({"spec": {k: v for k, v in source.items() if k != "path"}, "content": video_source.range_digest(source)})
    if kind == "dataset":
        h = (clip_attrs or {}).get("content_hash")
        if not h:
            raise ValueError("a clip already in the dataset must carry a content_hash attribute")
        return h
    raise ValueError(f"unknown source kind {kind!r}; known: synthetic, video, range, dataset")


def compute(ctx: StepContext) -> dict:
    src = ctx.job.source
    kind = src["kind"]
    if kind == "dataset":
        info = ctx.clip.array_info("source/rgb")
        shape, dtype = tuple(info["shape"]), info["dtype"]
        if len(shape) != 4 or shape[-1] != 3 or dtype != "uint8":
            raise ValueError(f"source/rgb has shape {shape} {dtype}; expected (T, H, W, 3) uint8")
        if shape[0] != ctx.clip.info.num_frames:
            raise ValueError(f"source/rgb has {shape[0]} frames but the clip says {ctx.clip.info.num_frames}")
        for sel in ctx.chunks():  # reads every chunk, one at a time: a corrupt array fails here, alone
            ctx.read("source/rgb", frames=sel)
        return {}
    if kind == "synthetic":
        from embodiswap.storage.sources import synthetic

        settings = synthetic.SynthSettings.model_validate(src["synth"])
        return write_synthetic(ctx, synthetic.iter_clip(src["action"], src["index"], settings, chunk_frames=ctx.chunk_frames),
                               settings.frames)
    if kind == "video":
        from embodiswap.storage.sources import video_source

        video_source.write_clip_arrays(ctx.clip, src, chunk_frames=ctx.chunk_frames)
        return {}
    if kind == "range":
        from embodiswap.storage.sources import video_source

        return video_source.write_range_arrays(ctx.clip, src, chunk_frames=ctx.chunk_frames)
    raise ValueError(f"unknown source kind {kind!r}")


def write_synthetic(ctx: StepContext, chunks, num_frames: int) -> dict:
    """Write a synthetic clip as it is rendered (`synthetic.iter_clip`): each per-frame array
    chunk by chunk, the target point at the end; returns the clip attributes to record."""
    from contextlib import ExitStack

    from embodiswap.storage.sources import synthetic

    with ExitStack() as stack:
        writers: dict = {}
        end = None
        for item in chunks:
            if isinstance(item, synthetic.ClipEnd):
                end = item
                continue
            for name, data in item.arrays.items():
                if name not in writers:
                    writers[name] = stack.enter_context(ctx.clip.array_writer(name, (num_frames, *data.shape[1:]), data.dtype))
                writers[name].append(data)
    ctx.write("annotations/target_point", end.target_point)
    return {"K": end.K.tolist(), "size": list(end.size), "num_frames": num_frames, "extra": end.extra}


task = make_task(STEP, compute, OUTPUTS)
