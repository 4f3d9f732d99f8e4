"""The Zarr 3 dataset: one group per clip, arrays time-first and chunked along time only.

Layout (the only code that knows it)::

    <name>.zarr/                 attrs: schema_version, created_by, image_codec, + caller's attrs
      clips/<clip_id>/           attrs: the `ClipAttrs` fields + steps: {step: StepMarker}
        source/rgb               (T, H, W, 3) uint8, ...  (known names: storage/schema.py)

Open it only through `Dataset.create` and `Dataset.open`. Writing follows one protocol, so that
a crash at any moment leaves nothing that looks done but is not:

1. optionally ``clip.mark_step(step, key=..., status="running")``;
2. ``clip.write_array(...)`` for each output array (or ``clip.array_writer(...)``, which takes
   it in pieces of frames, in order, so a long clip is never whole in memory): each array is
   written into a hidden folder beside its place and renamed into place when complete, so
   readers see the old array or the new one, never a half-written one;
3. ``clip.mark_step(step, key=...)`` only after all the step's arrays are written. A step is done
   when its marker says ``done`` with the expected key; anything else must be redone.

Concurrency: different clips may be written by different processes at once (each array and
each chunk then has one writer). Attribute updates (`Dataset.update_attrs`, `Clip.mark_step`,
...) re-read and rewrite the group's ``zarr.json`` under an exclusive ``flock`` on the group's
folder, so steps of one clip running in parallel do not lose each other's markers. Never write
one array from two processes. The store is a local (or POSIX-locking network) file system.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import fnmatch
import hashlib
import json
import math
import os
import re
import shutil
import socket
import sys
import time
import traceback
import uuid
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zarr
import zarr.errors
from pydantic import BaseModel, ConfigDict, Field, field_validator
from zarr.storage import LocalStore

from embodiswap.storage import schema
from embodiswap.storage.codecs import CodecSpec, parse_codec

SCHEMA_VERSION: int = 1
"""Version of the on-disk layout; a dataset with another version is refused by `Dataset.open`."""

DEFAULT_IMAGE_CODEC = "jpeg:90"
"""JPEG q90: 23x smaller than raw on real 640x480 frames at 43.5 dB PSNR, about 1 ms a frame to
encode and 1.5-3 ms to read back; the numbers and the alternatives are in README.md "Storage codecs"."""

IMAGE_CHUNK_BYTES = 2**20
"""Raw bytes per chunk of an image array: one 640x480 RGB frame, four at 320x240. Reading one
random 640x480 frame took 2.2 ms with one frame a chunk, 3.2 ms with two, 8.5 ms with four, and
whole-clip reads were no faster with bigger chunks (bench_storage.py)."""

ARRAY_CHUNK_BYTES = 16 * 2**20
"""Raw bytes per chunk of other arrays: per-frame vectors fit in one chunk, masks and depth
at 640x480 get 13 to 55 frames a chunk."""

RESERVED_DATASET_ATTRS = ("schema_version", "created_by", "image_codec")
STEP_STATUSES = ("done", "failed", "running")
_NAME_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


class DatasetError(RuntimeError):
    """A dataset or clip cannot be opened, read or written; the message says why and the fix."""


class DamagedArrayError(DatasetError):
    """A stored chunk is missing, fails its checksum or cannot be decoded.

    Attributes:
        dataset: the dataset folder.
        clip: the clip id.
        array: the array name, e.g. ``"composite/rgb"``.
        chunk: the chunk's key (file name), e.g. ``"c.3.0.0.0"``, or "" for the array's metadata.
        problem: what is wrong with it, one line.
    """

    def __init__(self, dataset: Path, clip: str, array: str, chunk: str, problem: str) -> None:
        self.dataset, self.clip, self.array, self.chunk, self.problem = dataset, clip, array, chunk, problem
        where = f"chunk {chunk}" if chunk else "its metadata (zarr.json)"
        super().__init__(
            f"clip {clip!r}: array {array!r} is damaged: {where} {problem}; fix: "
            f"`embodiswap run --out {dataset} --repair` recomputes the step that writes it"
        )


class DatasetLocked(DatasetError):
    """Another process holds the dataset's run lock; the message names it (PID, host, since)."""


class StepMarker(BaseModel):
    """The record of one step of one clip, kept in the clip's ``steps`` attribute."""

    model_config = ConfigDict(frozen=True, use_attribute_docstrings=True, extra="ignore")

    key: str
    """Cache key of the step's inputs, settings and code; a marker with another key is stale."""
    status: Literal["done", "failed", "running"]
    """``done``: all the step's arrays are written; ``failed``: see reason and error; ``running``."""
    reason: str = ""
    """Why the step failed (or a note on a done step), one line for people."""
    seconds: float = 0.0
    """Wall time the step took, seconds."""
    finished_at: str = ""
    """When the marker was written, ISO 8601 in UTC."""
    error: dict[str, Any] | None = None
    """For failures: ``{"type", "message", "where", "traceback_digest"}`` (see `describe_error`)."""


class ClipAttrs(BaseModel):
    """What a clip is: where it came from, what happens in it, its camera and size."""

    model_config = ConfigDict(frozen=True, use_attribute_docstrings=True, extra="forbid")

    source: str
    """Clip source name and reference, e.g. ``"synthetic"`` or ``"epic:P01_01"``."""
    action: str
    """The action performed: open, close, pour, cut or place (other names are allowed)."""
    hand: Literal["left", "right"]
    """The dominant hand of the interaction."""
    fps: float
    """Frame rate, frames per second."""
    K: list[list[float]]
    """Camera intrinsics, 3x3, pixels."""
    size: tuple[int, int]
    """Image size (W, H) in pixels."""
    num_frames: int
    """Frame count T of every time-first array of the clip."""
    content_hash: str = ""
    """`content_hash` of the source arrays, part of every step's cache key."""
    extra: dict[str, Any] = Field(default_factory=dict)
    """Anything else the source knows (seed, original frame range, ...), JSON values only."""

    @field_validator("fps")
    @classmethod
    def _fps_positive(cls, v: float) -> float:
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"fps must be a positive number, got {v}")
        return v

    @field_validator("K")
    @classmethod
    def _k_3x3(cls, v: list[list[float]]) -> list[list[float]]:
        k = np.asarray(v, dtype=np.float64)
        if k.shape != (3, 3) or not np.isfinite(k).all():
            raise ValueError(f"K must be a finite 3x3 matrix, got shape {k.shape}")
        return k.tolist()

    @field_validator("size")
    @classmethod
    def _size_positive(cls, v: tuple[int, int]) -> tuple[int, int]:
        if v[0] <= 0 or v[1] <= 0:
            raise ValueError(f"size is (W, H) in pixels and must be positive, got {v}")
        return v

    @field_validator("num_frames")
    @classmethod
    def _frames_non_negative(cls, v: int) -> int:
        if v < 0:
            raise ValueError(f"num_frames must be >= 0, got {v}")
        return v

    @field_validator("extra")
    @classmethod
    def _extra_json(cls, v: dict[str, Any]) -> dict[str, Any]:
        try:
            return json.loads(json.dumps(v, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"extra must hold JSON values only: {exc}") from None

    def to_attrs(self) -> dict[str, Any]:
        """The fields as JSON values, as stored in the clip group's attributes."""
        return self.model_dump(mode="json")


def content_hash(arrays: Iterable[np.ndarray]) -> str:
    """A stable SHA-256 hex digest of arrays: each one's dtype, shape and C-order bytes.

    Args:
        arrays: the arrays, in a fixed order (the order is part of the hash).

    Returns:
        64 hex characters; equal for equal arrays on any machine (dtype includes byte order).
    """
    digest = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        digest.update(f"{a.dtype.str}{a.shape};".encode())
        digest.update(a.reshape(-1).view(np.uint8).data)
    return digest.hexdigest()


def describe_error(exc: BaseException) -> dict[str, Any]:
    """The ``error`` dict of a failed step's marker.

    Returns:
        ``type`` (exception class name), ``message``, ``where`` (``file:line in function`` of
        the innermost frame) and ``traceback_digest`` (12 hex characters of the SHA-256 of the
        formatted traceback, so equal failures across clips group together).
    """
    frames = traceback.extract_tb(exc.__traceback__)
    where = f"{Path(frames[-1].filename).name}:{frames[-1].lineno} in {frames[-1].name}" if frames else ""
    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return {
        "type": type(exc).__name__,
        "message": str(exc),
        "where": where,
        "traceback_digest": hashlib.sha256(text.encode()).hexdigest()[:12],
    }


def is_image_array(shape: tuple[int, ...], dtype: np.dtype) -> bool:
    """True for uint8 RGB frames (T, H, W, 3): the arrays that take the dataset's image codec."""
    return np.dtype(dtype) == np.uint8 and len(shape) == 4 and shape[3] == 3


def default_chunk_frames(shape: tuple[int, ...], dtype: np.dtype, codec: CodecSpec) -> int:
    """Frames per chunk of a time-first array: `IMAGE_CHUNK_BYTES` raw for image frames (any
    codec), `ARRAY_CHUNK_BYTES` for the rest."""
    frame_bytes = max(1, int(np.prod(shape[1:], dtype=np.int64)) * np.dtype(dtype).itemsize)
    target = IMAGE_CHUNK_BYTES if codec.is_image or is_image_array(shape, dtype) else ARRAY_CHUNK_BYTES
    return int(max(1, min(target // frame_bytes, shape[0] if shape else 1)))


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _created_by() -> str:
    try:
        return f"embodiswap {metadata.version('embodiswap')}"
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "embodiswap"


def _check_name(name: str, what: str) -> list[str]:
    parts = str(name).strip("/").split("/")
    if not name or not all(_NAME_PART.match(p) for p in parts):
        raise DatasetError(
            f"invalid {what} {name!r}: use '/'-separated parts of letters, digits, '_', '-', '.' "
            "that start with a letter or digit"
        )
    return parts


def _read_node(folder: Path) -> dict[str, Any] | None:
    """A Zarr v3 node's metadata from ``folder/zarr.json``, or None where there is none."""
    try:
        return json.loads((folder / "zarr.json").read_text())
    except (FileNotFoundError, NotADirectoryError):
        return None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(
            f"{folder / 'zarr.json'} is not valid JSON ({exc}): the store is damaged there; restore the file "
            "from a copy, or delete that folder and rerun the step (or the clip) that wrote it"
        ) from None


@contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """An exclusive flock on a folder (the folder itself: zarr replaces files by renaming)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


LOCK_FILE = ".embodiswap-run.lock"
"""The run lock inside a dataset folder: an flock held by the writing process, and a JSON record
of who holds it (pid, host, since, command) for the message the next writer gets."""


def lock_holder(path: str | os.PathLike) -> dict[str, Any] | None:
    """The record of the process that holds (or last held) a dataset's run lock, or None."""
    try:
        text = (Path(path) / LOCK_FILE).read_text()
        return json.loads(text) if text.strip() else None
    except (OSError, ValueError):
        return None


def _describe_holder(h: dict[str, Any] | None) -> str:
    if not h:
        return "another process (no record)"
    return f"PID {h.get('pid')} on {h.get('host')} since {h.get('since')} ({h.get('command', '')})".replace(" ()", "")


@contextmanager
def dataset_lock(path: str | os.PathLike, *, wait_s: float = 0.0, poll_s: float = 0.5,
                 note=None) -> Iterator[dict[str, Any]]:
    """Hold a dataset's run lock: one writing run per dataset at a time.

    The lock is an exclusive ``flock`` on ``<dataset>/.embodiswap-run.lock``, so the kernel
    frees it when its process dies (SIGKILL included); the file's JSON record says who holds it.
    A record left by a dead process (the flock free, or the PID gone on this host) is stale:
    it is cleared and ``note`` (default: stderr) is told.

    Args:
        path: the dataset folder (created if missing: a first run locks it before writing).
        wait_s: how long to wait for a holder to finish; 0 refuses at once.
        poll_s: how often to retry while waiting.
        note: called with a line when a stale lock is cleared.

    Raises:
        DatasetLocked: another live process holds it (PID, host, since when).
    """
    folder = Path(path).expanduser().absolute()
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_FILE
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    deadline = time.monotonic() + max(0.0, wait_s)
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise DatasetLocked(
                        f"dataset {folder} is being written by {_describe_holder(lock_holder(folder))}: wait for it "
                        f"to finish (or pass --wait-lock SECONDS); if that process is gone, remove {lock}"
                    ) from None
                time.sleep(poll_s)
        old = lock_holder(folder)
        if old and old.get("pid") != os.getpid():
            (note or (lambda m: print(m, file=sys.stderr)))(
                f"cleared a stale lock on {folder} left by {_describe_holder(old)} (that process is gone)")
        record = {"pid": os.getpid(), "host": socket.gethostname(), "since": _now(),
                  "command": " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))[:300]}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(record).encode(), 0)
        try:
            yield record
        finally:
            os.ftruncate(fd, 0)
    finally:
        os.close(fd)  # releases the flock


@dataclass(frozen=True)
class _WritePlan:
    """A checked write: array path parts, the data, its codec and frames per chunk."""

    parts: list[str]
    data: np.ndarray
    spec: CodecSpec
    chunk_frames: int


class ArrayWriter:
    """Writes one time-first array piece by piece, in frame order (`Clip.array_writer`).

    Attributes:
        ref: after a successful close, the JSON reference `Clip.write_array` returns.
        written: frames appended so far.
    """

    def __init__(self, clip: Clip, parts: list[str], shape: tuple[int, ...], dtype: np.dtype, spec: CodecSpec,
                 chunk_frames: int, info: ClipAttrs, where: str) -> None:
        self._clip, self._parts, self.shape, self.dtype = clip, parts, shape, dtype
        self._spec, self._frames, self._info, self._where = spec, chunk_frames, info, where
        self.name = "/".join(parts)
        self._temp, self._final, self._array = clip._create_temp(parts, shape, dtype, spec, chunk_frames)
        self._hash = hashlib.sha256(f"{dtype.str}{shape};".encode())
        self._pending: list[np.ndarray] = []
        self._pending_frames = 0
        self._flushed = 0
        self.written = 0
        self.ref: dict[str, Any] | None = None
        self._closed = False

    def __enter__(self) -> ArrayWriter:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()

    def append(self, data: np.ndarray) -> None:
        """Add the next frames (n, ...) of the array; they are checked like `write_array`'s data."""
        if self._closed:
            raise DatasetError(f"{self._where}: the writer is closed")
        data = np.asarray(data)
        if data.dtype != self.dtype or data.shape[1:] != self.shape[1:]:
            self.abort()
            raise DatasetError(f"{self._where}: a piece of shape {data.shape} {data.dtype} does not fit the array "
                               f"{self.shape} {self.dtype}")
        if self.written + data.shape[0] > self.shape[0]:
            self.abort()
            raise DatasetError(f"{self._where}: {self.written + data.shape[0]} frames written, the array has {self.shape[0]}")
        problem = schema.check_array(self.name, data, num_frames=data.shape[0], size_wh=tuple(self._info.size))
        if problem:
            self.abort()
            raise DatasetError(f"{self._where}: {problem}")
        if data.shape[0] == 0:
            return
        data = np.ascontiguousarray(data)
        self._hash.update(data.reshape(-1).view(np.uint8).data)
        self._pending.append(data)
        self._pending_frames += data.shape[0]
        self.written += data.shape[0]
        self._flush(final=False)

    def _flush(self, final: bool) -> None:
        """Write every whole storage chunk that is pending (and, when ``final``, the rest)."""
        c = self._frames
        whole = (self._pending_frames // c) * c
        n = self._pending_frames if final else whole
        if n == 0:
            return
        block = self._pending[0] if len(self._pending) == 1 else np.concatenate(self._pending, axis=0)
        try:
            self._array[self._flushed : self._flushed + n] = block[:n]
        except BaseException:
            self.abort()
            raise
        rest = block[n:]
        self._pending = [rest] if rest.shape[0] else []
        self._pending_frames = rest.shape[0]
        self._flushed += n

    def close(self) -> dict[str, Any]:
        """Write what is pending and move the array into place; every frame must be written."""
        if self._closed:
            return self.ref or {}
        if self.written != self.shape[0]:
            self.abort()
            raise DatasetError(f"{self._where}: only {self.written} of {self.shape[0]} frames were written")
        self._flush(final=True)
        try:
            self._clip._finish_temp(self._parts, self._temp, self._final)
        except BaseException:
            self.abort()
            raise
        self._closed = True
        self.ref = {
            "path": str(self._clip.dataset.path), "clip": self._clip.id, "name": self.name, "shape": list(self.shape),
            "dtype": self.dtype.name, "codec": str(self._spec), "chunk_frames": self._frames,
            "sha256": self._hash.hexdigest(),
        }
        return self.ref

    def abort(self) -> None:
        """Drop the temporary array; the array stored before (if any) stays as it was."""
        if not self._closed:
            self._closed = True
            self._pending = []
            shutil.rmtree(self._temp, ignore_errors=True)


class FrameReader:
    """A lazily read time-first array of a clip (`Clip.frames`): frames are read on indexing.

    ``reader[t]`` reads the storage chunk frame ``t`` lies in and keeps it, so reading frames
    in order decodes each chunk once; ``reader[a:b]`` reads that range. ``np.asarray(reader)``
    reads everything (what a caller that needs the whole array gets).
    """

    def __init__(self, clip: Clip, name: str) -> None:
        self._clip, self.name = clip, name
        array = clip._open_array(name)
        self.shape: tuple[int, ...] = tuple(array.shape)
        self.dtype = array.dtype
        self.ndim = len(self.shape)
        self._chunk = int(array.chunks[0]) if self.ndim else 1
        self._cached: tuple[int, np.ndarray] | None = None

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, index):
        if isinstance(index, (int, np.integer)):
            t = int(index) + (self.shape[0] if index < 0 else 0)
            if not 0 <= t < self.shape[0]:
                raise IndexError(f"frame {index} of {self.name} ({self.shape[0]} frames)")
            c = t // self._chunk
            if self._cached is None or self._cached[0] != c:
                self._cached = (c, self._clip.read_array(self.name, frames=slice(c * self._chunk, (c + 1) * self._chunk)))
            return self._cached[1][t - c * self._chunk]
        if isinstance(index, slice):
            return self._clip.read_array(self.name, frames=index)
        if isinstance(index, tuple) and index and isinstance(index[0], (int, np.integer, slice)):
            return self[index[0]][index[1:]] if isinstance(index[0], (int, np.integer)) else self[index[0]][(slice(None), *index[1:])]
        return np.asarray(self)[index]

    def __array__(self, dtype=None, copy=None):
        a = self._clip.read_array(self.name)
        return a if dtype is None else a.astype(dtype)

    def __getattr__(self, attr: str):
        """Any other array method or attribute (``copy``, ``any``, ``astype``, ...) is the whole
        array's, read once: code that needs the whole clip still works, it just holds it."""
        if attr.startswith("_"):
            raise AttributeError(attr)
        whole = self.__dict__.get("_whole")
        if whole is None:
            whole = self.__dict__["_whole"] = np.asarray(self)
        return getattr(whole, attr)

    def __iter__(self):
        for t in range(self.shape[0]):
            yield self[t]


def _replace_folder(new: Path, final: Path) -> None:
    """Move ``new`` to ``final``; an old ``final`` is moved aside first, then removed."""
    if final.exists():
        old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex}")
        os.rename(final, old)
        os.rename(new, final)
        shutil.rmtree(old)
    else:
        os.rename(new, final)


class Dataset:
    """A dataset of clips on disk. Get one with `Dataset.create` or `Dataset.open`.

    Attributes:
        path: the dataset folder (``<name>.zarr``), absolute.
        mode: ``"r"`` (read only) or ``"r+"``.
    """

    def __init__(self, path: Path, mode: str) -> None:
        self.path = path
        self.mode = mode
        self._store = LocalStore(path, read_only=(mode == "r"))

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r}, mode={self.mode!r})"

    # -- constructors -------------------------------------------------------------------------

    @classmethod
    def create(cls, path: str | os.PathLike, *, attrs: dict | None = None, image_codec: str | None = None) -> Dataset:
        """Create a dataset, or open the compatible one already at ``path`` (idempotent).

        Args:
            path: folder of the dataset, by convention ``<name>.zarr``.
            attrs: JSON attributes for the root group (robot, pipeline settings, ...); on an
                existing dataset they are merged into its attributes.
            image_codec: codec spec for uint8 (T, H, W, 3) arrays (see storage/codecs.py); None
                means the existing dataset's codec, or `DEFAULT_IMAGE_CODEC` for a new one.

        Raises:
            DatasetError: ``path`` holds something that is not a dataset, a dataset of another
                schema version, or one with a different image codec; or bad ``attrs``/codec.
        """
        path = Path(path).expanduser().absolute()
        attrs = dict(attrs or {})
        bad = [k for k in attrs if k in RESERVED_DATASET_ATTRS]
        if bad:
            raise DatasetError(f"dataset attrs {bad} are set by embodiswap itself; rename them")
        _check_json(attrs, f"attrs of dataset {path}")
        spec = None if image_codec is None else _parse_codec(image_codec, f"dataset {path}")
        if path.exists() and not path.is_dir():
            raise DatasetError(f"{path} is a file, not a dataset folder: choose a new path")
        # zarr writes zarr.json as "zarr.<uuid>.partial" and renames it: another process may be
        # creating this very dataset. List the folder before looking for zarr.json: a creator
        # writes zarr.json before anything else, so what was there before a missing zarr.json is
        # not its work (the other order races with a creator that adds `clips/` in between)
        entries = list(path.iterdir()) if path.exists() else []
        if path.exists() and _read_node(path) is None and any(
            not fnmatch.fnmatch(p.name, "zarr.*.partial") and p.name != LOCK_FILE for p in entries
        ):
            raise DatasetError(
                f"{path} exists and is not a dataset (no zarr.json): choose a new path or remove it"
            )
        if _read_node(path) is None:
            root_attrs = {
                "schema_version": SCHEMA_VERSION,
                "created_by": _created_by(),
                "image_codec": str(spec or parse_codec(DEFAULT_IMAGE_CODEC)),
                **attrs,
            }
            store = LocalStore(path)
            try:
                zarr.create_group(store, attributes=root_attrs, zarr_format=3, overwrite=False)
            except zarr.errors.ContainsGroupError:
                pass  # another process created it just now: open it below like any existing one
            else:
                _require_group(store, "clips")
                return cls(path, "r+")
        dataset = cls.open(path, "r+")
        existing = dataset.image_codec
        if spec is not None and str(spec) != existing:
            raise DatasetError(
                f"dataset {path} stores images as {existing!r}, not {str(spec)!r}: pass "
                f"image_codec={existing!r} (or leave it out), or write to a new dataset"
            )
        changed = {k: v for k, v in attrs.items() if dataset.attrs.get(k) != v}
        if changed:
            dataset.update_attrs(**changed)
        return dataset

    @classmethod
    def open(cls, path: str | os.PathLike, mode: str = "r+") -> Dataset:
        """Open an existing dataset.

        Args:
            path: the dataset folder.
            mode: ``"r"`` to read only, ``"r+"`` to read and write.

        Raises:
            DatasetError: no such folder, not a Zarr v3 group, not an embodiswap dataset, or
                a schema version this code does not read.
        """
        if mode not in ("r", "r+"):
            raise DatasetError(f"mode must be 'r' or 'r+', got {mode!r}")
        path = Path(path).expanduser().absolute()
        if not path.exists():
            raise DatasetError(
                f"no dataset at {path}: make one with `embodiswap synth --out {path}` or Dataset.create()"
            )
        node = _read_node(path) if path.is_dir() else None
        if node is None:
            hint = " (it looks like a Zarr v2 store; this reads Zarr v3)" if (path / ".zgroup").exists() else ""
            raise DatasetError(f"{path} is not a dataset: no zarr.json in it{hint}; give the folder made by `embodiswap synth` or Dataset.create()")
        if node.get("node_type") != "group":
            raise DatasetError(f"{path} is a Zarr {node.get('node_type')}, not a dataset group; give the dataset's root folder")
        version = node.get("attributes", {}).get("schema_version")
        if version is None:
            raise DatasetError(f"{path} is a Zarr group but not an embodiswap dataset (no schema_version attribute)")
        if version != SCHEMA_VERSION:
            raise DatasetError(
                f"{path} has schema_version {version}; this embodiswap reads schema_version {SCHEMA_VERSION}. "
                "Open it with the embodiswap version that wrote it, or re-create the dataset from its sources"
            )
        return cls(path, mode)

    # -- dataset attributes -------------------------------------------------------------------

    @property
    def attrs(self) -> dict[str, Any]:
        """The root group's attributes, read now (a copy; change them with `update_attrs`)."""
        return dict((_read_node(self.path) or {}).get("attributes", {}))

    @property
    def image_codec(self) -> str:
        """The codec spec of uint8 (T, H, W, 3) arrays written without an explicit codec."""
        return str(self.attrs.get("image_codec", DEFAULT_IMAGE_CODEC))

    def update_attrs(self, **kv: Any) -> None:
        """Merge ``kv`` into the root attributes (the reserved ones cannot be changed)."""
        self._require_writable()
        bad = [k for k in kv if k in RESERVED_DATASET_ATTRS]
        if bad:
            raise DatasetError(f"dataset attrs {bad} are set by embodiswap itself and cannot be changed")
        _check_json(kv, f"attrs of dataset {self.path}")
        _update_group_attrs(self._store, self.path, "", lambda attrs: {**attrs, **kv})

    # -- clips --------------------------------------------------------------------------------

    def clip_ids(self) -> list[str]:
        """The ids of all clips, sorted."""
        clips = self.path / "clips"
        if not clips.is_dir():
            return []
        return sorted(p.name for p in clips.iterdir() if not p.name.startswith(".") and (p / "zarr.json").is_file())

    def has_clip(self, clip_id: str) -> bool:
        """True when a clip with this id exists."""
        return bool(_NAME_PART.match(str(clip_id))) and (self.path / "clips" / clip_id / "zarr.json").is_file()

    def clip(self, clip_id: str) -> Clip:
        """The clip with this id.

        Raises:
            DatasetError: no such clip; the message names the known ids.
        """
        if not self.has_clip(clip_id):
            ids = self.clip_ids()
            known = ", ".join(ids[:20]) + (f", ... ({len(ids)} in all)" if len(ids) > 20 else "")
            raise DatasetError(f"no clip {clip_id!r} in {self.path}; known clips: {known or 'none'}")
        return Clip(self, clip_id)

    def clips(self) -> list[Clip]:
        """All clips, sorted by id."""
        return [Clip(self, i) for i in self.clip_ids()]

    def create_clip(self, clip_id: str, attrs: ClipAttrs | dict) -> Clip:
        """Create a clip, or return the existing one (idempotent).

        An existing clip with the same attributes is left as it is. One whose attributes differ
        (another source, frame count, content hash, ...) takes the new attributes and loses its
        step markers, so every step is redone; its arrays stay until they are rewritten. An empty
        ``content_hash`` keeps the stored one.

        Args:
            clip_id: letters, digits, ``_``, ``-``, ``.``; starting with a letter or digit.
            attrs: the clip's `ClipAttrs` (or a dict of its fields).
        """
        self._require_writable()
        _check_name(clip_id, "clip id")
        if "/" in clip_id:
            raise DatasetError(f"invalid clip id {clip_id!r}: no '/' allowed")
        try:
            info = attrs if isinstance(attrs, ClipAttrs) else ClipAttrs.model_validate(attrs)
        except ValueError as exc:
            raise DatasetError(f"clip {clip_id!r}: bad attributes: {exc}") from None
        fields = info.to_attrs()
        clip = Clip(self, clip_id)
        if not self.has_clip(clip_id):
            _require_group(self._store, "clips")
            try:
                zarr.create_group(self._store, path=f"clips/{clip_id}", attributes={**fields, "steps": {}}, overwrite=False)
                return clip
            except zarr.errors.ContainsGroupError:
                pass  # created by another process since the check

        def renew(current: dict[str, Any]) -> dict[str, Any]:
            new = dict(fields)
            if not new["content_hash"]:  # "" means not known by this caller, not "changed"
                new["content_hash"] = current.get("content_hash", "")
            if all(current.get(k) == v for k, v in new.items()):
                return current
            return {**current, **new, "steps": {}}

        _update_group_attrs(self._store, clip._dir, f"clips/{clip_id}", renew)
        return clip

    def delete_clip(self, clip_id: str) -> None:
        """Remove a clip and all its arrays (no error if it does not exist)."""
        self._require_writable()
        _check_name(clip_id, "clip id")
        folder = self.path / "clips" / clip_id
        if folder.exists():
            trash = folder.with_name(f".{clip_id}.deleted-{uuid.uuid4().hex}")
            os.rename(folder, trash)
            shutil.rmtree(trash)

    def verify(self, *, decode: bool = True) -> dict[str, list[DatasetError]]:
        """Check every clip (`Clip.verify`): clip id -> problems (an unreadable clip ``zarr.json``
        is one problem of that clip). Clips with no problem are left out."""
        out: dict[str, list[DatasetError]] = {}
        folder = self.path / "clips"
        ids = sorted(p.name for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")) if folder.is_dir() else []
        for cid in ids:
            try:
                if _read_node(folder / cid) is None:
                    continue
                problems = Clip(self, cid).verify(decode=decode)
            except DatasetError as exc:
                problems = [exc]
            if problems:
                out[cid] = list(problems)
        return out

    def _require_writable(self) -> None:
        if self.mode != "r+":
            raise DatasetError(f"{self.path} was opened read-only; open it with Dataset.open(path, mode='r+') to write")


class Clip:
    """One clip of a dataset: its attributes, arrays and step markers.

    Attributes:
        id: the clip id.
        dataset: the dataset it belongs to.
    """

    def __init__(self, dataset: Dataset, clip_id: str) -> None:
        self.dataset = dataset
        self.id = clip_id
        self._dir = dataset.path / "clips" / clip_id
        self._zpath = f"clips/{clip_id}"
        self._arrays: dict[str, tuple[tuple[int, int], zarr.Array]] = {}  # name -> (zarr.json version, array)

    def __repr__(self) -> str:
        return f"Clip({self.id!r} in {str(self.dataset.path)!r})"

    # -- attributes ---------------------------------------------------------------------------

    @property
    def attrs(self) -> dict[str, Any]:
        """The clip group's attributes, read now: the `ClipAttrs` fields, ``steps``, and more."""
        node = _read_node(self._dir)
        if node is None:
            raise DatasetError(f"clip {self.id!r} no longer exists in {self.dataset.path}")
        return dict(node.get("attributes", {}))

    @property
    def info(self) -> ClipAttrs:
        """The clip's `ClipAttrs`, parsed from its attributes."""
        attrs = self.attrs
        try:
            return ClipAttrs.model_validate({k: attrs[k] for k in ClipAttrs.model_fields if k in attrs})
        except ValueError as exc:
            raise DatasetError(f"clip {self.id!r} in {self.dataset.path} has bad attributes: {exc}") from None

    @property
    def acting_hand(self) -> str:
        """The hand the robot replaces: the hands step's dominant hand where it has run (a video
        source asked for `auto` stores "right" in `info.hand` until then), else the source's."""
        attrs = self.attrs
        return str(attrs.get("hands_dominant") or attrs.get("hand") or "right")

    def update_attrs(self, **kv: Any) -> None:
        """Merge ``kv`` into the clip's attributes; `ClipAttrs` fields are validated.

        Use `mark_step` for step markers; ``steps`` cannot be set here.
        """
        self.dataset._require_writable()
        if "steps" in kv:
            raise DatasetError(f"clip {self.id!r}: set step markers with mark_step(), not update_attrs(steps=...)")
        _check_json(kv, f"attrs of clip {self.id!r}")

        def merge(current: dict[str, Any]) -> dict[str, Any]:
            merged = {**current, **kv}
            try:
                fields = ClipAttrs.model_validate({k: merged[k] for k in ClipAttrs.model_fields if k in merged}).to_attrs()
            except ValueError as exc:
                raise DatasetError(f"clip {self.id!r}: bad attributes: {exc}") from None
            return {**merged, **{k: fields[k] for k in kv if k in fields}}

        _update_group_attrs(self.dataset._store, self._dir, self._zpath, merge)

    # -- arrays -------------------------------------------------------------------------------

    def write_array(
        self, name: str, data: np.ndarray, *, codec: str | None = None, chunk_frames: int | None = None
    ) -> dict[str, Any]:
        """Write a whole time-first array, replacing any array of that name.

        The array is checked first (dtype, shape, values of known names: storage/schema.py),
        then written into a hidden folder and renamed into place, so bad input or a crash never
        damages what was stored before. Chunks span ``chunk_frames`` frames and the whole of
        every other axis.

        Args:
            name: path in the clip, ``"group/array"``, e.g. ``"source/rgb"``.
            data: the array, time first (``data.shape[0]`` is T for per-frame arrays).
            codec: codec spec (storage/codecs.py); None picks by kind: uint8 (T, H, W, 3) take
                the dataset's image codec, everything else ``zstd``.
            chunk_frames: frames per chunk; None picks from the frame size (`default_chunk_frames`).

        Returns:
            A JSON reference: ``path`` (dataset), ``clip``, ``name``, ``shape``, ``dtype``,
            ``codec``, ``chunk_frames`` and ``sha256`` (`content_hash` of ``data`` as given,
            before any lossy encoding).

        Raises:
            DatasetError: bad name, data that break the known family's rule, a codec that
                cannot store this array, or a read-only dataset.
        """
        self.dataset._require_writable()
        return self._commit(self._plan(name, data, codec, chunk_frames, self.info))

    def write_arrays(self, arrays: Mapping[str, np.ndarray], *, codec: str | None = None) -> list[dict[str, Any]]:
        """Write several arrays (e.g. a step's whole group) after checking all of them.

        A bad array among them raises before any of them is written. Each is then written as
        `write_array` does.

        Args:
            arrays: name -> array, e.g. ``{"hands/keypoints_2d": ..., "hands/valid": ...}``.
            codec: codec spec for all of them; None picks by kind, as in `write_array`.

        Returns:
            The references of `write_array`, in the order of ``arrays``.
        """
        self.dataset._require_writable()
        info = self.info
        plans = [self._plan(name, data, codec, None, info) for name, data in arrays.items()]
        return [self._commit(plan) for plan in plans]

    def array_writer(self, name: str, shape: tuple[int, ...], dtype: Any, *, codec: str | None = None,
                     chunk_frames: int | None = None) -> ArrayWriter:
        """Write a time-first array in pieces of frames, in frame order, without holding it whole.

        The same array as `write_array` of the whole: the same checks (per piece, plus the
        declared shape against the clip), the same chunks and codec, the same ``sha256``
        (computed as the frames arrive), and the same replacement: the frames go to a hidden
        folder that is renamed into place only when every frame is written, so readers see the
        old array or the new one. Pieces may have any length; whole storage chunks are encoded
        at once (a JPEG chunk is never decoded and re-encoded).

            with clip.array_writer("composite/rgb", (T, H, W, 3), np.uint8) as w:
                for start in range(0, T, 8):
                    w.append(frames_from(start))

        Args:
            name: path in the clip, e.g. ``"render/rgb"``.
            shape: the whole array's shape, time first.
            dtype: its dtype.
            codec, chunk_frames: as in `write_array`.

        Returns:
            An `ArrayWriter`; use it as a context manager (an exception inside removes the
            temporary array and keeps the old one). Its ``ref`` is `write_array`'s reference.
        """
        self.dataset._require_writable()
        parts = _check_name(name, "array name")
        name = "/".join(parts)
        shape = tuple(int(n) for n in shape)
        dtype = np.dtype(dtype)
        where = f"clip {self.id!r} in {self.dataset.path}: cannot write {name}"
        if len(shape) == 0 or dtype.kind not in "biuf":
            raise DatasetError(f"{where}: need a time-first numeric or bool array, got {dtype} shape {shape}")
        info = self.info
        # the declared shape and dtype against the table: an empty piece of the same frame shape
        probe = np.empty((0, *shape[1:]), dtype)
        problem = schema.check_array(name, probe, num_frames=0, size_wh=tuple(info.size))
        fam = schema.family(name)
        if problem is None and fam is not None and fam.shape and fam.shape[0] == "T" and shape[0] != info.num_frames:
            problem = (f"{name} must have the clip's T={info.num_frames} frames; got shape {shape}")
        if problem:
            raise DatasetError(f"{where}: {problem}")
        spec = self._codec_for(probe, codec, where)
        frames = self._frames_per_chunk(shape, dtype, spec, chunk_frames, where)
        self._check_place(parts, where)
        return ArrayWriter(self, parts, shape, dtype, spec, frames, info, where)

    def frames(self, name: str) -> FrameReader:
        """A read-only, lazily read view of a time-first array: ``reader[t]`` or ``reader[a:b]``
        reads only the storage chunks those frames lie in (the last chunk read is kept).

        It has ``shape``, ``dtype``, ``ndim`` and ``len``, so code that indexes frames one at a
        time works on it as on the array, holding one chunk instead of the clip.
        """
        return FrameReader(self, name)

    def read_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """All arrays under a group, e.g. ``read_arrays("annotations")``, by their full names."""
        parts = _check_name(prefix, "group name")
        head = "/".join(parts) + "/"
        return {name: self.read_array(name) for name in self.array_names() if name.startswith(head)}

    @staticmethod
    def _frames_per_chunk(shape: tuple[int, ...], dtype: np.dtype, spec: CodecSpec, chunk_frames: int | None, where: str) -> int:
        """Frames per chunk of a new array: the given number (at least 1) or the size-based default."""
        frames = default_chunk_frames(shape, dtype, spec) if chunk_frames is None else int(chunk_frames)
        if frames < 1:
            raise DatasetError(f"{where}: chunk_frames must be >= 1, got {chunk_frames}")
        return frames

    def _check_place(self, parts: list[str], where: str) -> None:
        """An array may go at ``parts``: no group stands there and no array above it."""
        name = "/".join(parts)
        node = _read_node(self._dir.joinpath(*parts))
        if node is not None and node.get("node_type") != "array":
            raise DatasetError(f"{where}: {name} is a group; delete it first with clip.delete({name!r})")
        for i in range(1, len(parts)):
            parent = _read_node(self._dir.joinpath(*parts[:i]))
            if parent is not None and parent.get("node_type") == "array":
                raise DatasetError(f"{where}: {'/'.join(parts[:i])} is an array, not a group")

    def _plan(self, name: str, data: np.ndarray, codec: str | None, chunk_frames: int | None, info: ClipAttrs) -> _WritePlan:
        """Every check of a write, with no side effect; raises DatasetError."""
        parts = _check_name(name, "array name")
        name = "/".join(parts)
        data = np.asarray(data)
        where = f"clip {self.id!r} in {self.dataset.path}: cannot write {name}"
        if data.ndim == 0 or data.dtype.kind not in "biuf":
            raise DatasetError(f"{where}: need a time-first numeric or bool array, got {data.dtype} shape {data.shape}")
        problem = schema.check_array(name, data, num_frames=info.num_frames, size_wh=tuple(info.size))
        if problem:
            raise DatasetError(f"{where}: {problem}")
        spec = self._codec_for(data, codec, where)
        frames = self._frames_per_chunk(data.shape, data.dtype, spec, chunk_frames, where)
        self._check_place(parts, where)
        return _WritePlan(parts, data, spec, frames)

    def _create_temp(self, parts: list[str], shape: tuple[int, ...], dtype: np.dtype, spec: CodecSpec,
                     frames: int) -> tuple[Path, Path, zarr.Array]:
        """A new empty array in a hidden folder beside its place: (temp folder, final folder, array)."""
        name = "/".join(parts)
        final = self._dir.joinpath(*parts)
        for stale in final.parent.glob(f".{final.name}.*-*"):  # left by a writer that was killed
            shutil.rmtree(stale, ignore_errors=True)
        fam = schema.family(name)
        temp = final.with_name(f".{final.name}.tmp-{uuid.uuid4().hex}")
        try:
            array = zarr.create_array(
                LocalStore(temp),
                shape=shape,
                dtype=dtype,
                chunks=(min(frames, max(1, shape[0])), *shape[1:]),
                # "c.7.0.0.0" files in one folder: nested chunk folders made replacing an array 10x slower
                chunk_key_encoding={"name": "default", "separator": "."},
                # every chunk stored: zarr's check for all-fill-value chunks cost 5x the write of
                # an uncompressed 640x480 frame, and a full array never depends on missing chunks
                config={"write_empty_chunks": True},
                dimension_names=[d if isinstance(d, str) else None for d in fam.shape] if fam else None,
                zarr_format=3,
                **spec.zarr_codecs(dtype),
            )
        except BaseException:
            shutil.rmtree(temp, ignore_errors=True)
            raise
        return temp, final, array

    def _finish_temp(self, parts: list[str], temp: Path, final: Path) -> None:
        """Move a completely written temp array into place (its parent groups made first)."""
        # the parent groups only once the array is written: a failed write (disk full) adds nothing
        for i in range(1, len(parts)):
            if _read_node(self._dir.joinpath(*parts[:i])) is None:
                _require_group(self.dataset._store, f"{self._zpath}/{'/'.join(parts[:i])}")
        _replace_folder(temp, final)

    def _commit(self, plan: _WritePlan) -> dict[str, Any]:
        parts, data, spec, frames = plan.parts, plan.data, plan.spec, plan.chunk_frames
        name = "/".join(parts)
        temp, final, array = self._create_temp(parts, data.shape, data.dtype, spec, frames)
        try:
            array[...] = data
            self._finish_temp(parts, temp, final)
        except BaseException:
            shutil.rmtree(temp, ignore_errors=True)
            raise
        return {
            "path": str(self.dataset.path),
            "clip": self.id,
            "name": name,
            "shape": list(data.shape),
            "dtype": data.dtype.name,
            "codec": str(spec),
            "chunk_frames": frames,
            "sha256": content_hash([data]),
        }

    def _codec_for(self, data: np.ndarray, codec: str | None, where: str) -> CodecSpec:
        if codec is None:
            image = is_image_array(data.shape, data.dtype)
            return _parse_codec(self.dataset.image_codec if image else "zstd", where)
        spec = _parse_codec(codec, where)
        problem = spec.check_array(data.shape, data.dtype)
        if problem:
            raise DatasetError(f"{where}: {problem}; use codec='zstd' for this array")
        return spec

    def read_array(self, name: str, frames: slice | int | None = None) -> np.ndarray:
        """Read an array, whole or a range of frames along time.

        Args:
            name: path in the clip, e.g. ``"source/rgb"``.
            frames: a slice (or one index) along the time axis; None reads everything.

        Raises:
            DatasetError: no such array; the message lists the clip's arrays.
        """
        array = self._open_array(name)
        sel = slice(None) if frames is None else frames
        index = range(array.shape[0])[sel] if array.ndim else range(0)
        if isinstance(index, int):
            index = range(index, index + 1)
        if len(index):
            lo, hi = min(index[0], index[-1]), max(index[0], index[-1])
            self._check_chunks(name, array, lo // array.chunks[0], hi // array.chunks[0] + 1)
        try:
            return array[...] if frames is None else array[frames]
        except (DatasetError, MemoryError):
            raise
        except Exception as exc:  # a checksum mismatch, a truncated image, a garbled blob: find the chunk
            self._raise_bad_chunk(name, array, exc)
            raise

    def _chunk_files(self, name: str, array: zarr.Array, first: int = 0, stop: int | None = None) -> list[tuple[int, str, Path]]:
        """(chunk index along time, chunk key, file) for chunks ``first``..``stop`` of a time-chunked array."""
        n = -(-array.shape[0] // array.chunks[0]) if array.ndim and array.shape[0] else 0
        stop = n if stop is None else min(stop, n)
        folder = self._dir.joinpath(*name.split("/"))
        rest = (0,) * (array.ndim - 1)
        out = []
        for i in range(first, stop):
            key = array.metadata.encode_chunk_key((i, *rest))
            out.append((i, key, folder.joinpath(*key.split("/"))))
        return out

    def _check_chunks(self, name: str, array: zarr.Array, first: int = 0, stop: int | None = None) -> None:
        """Every chunk file of the range exists (zarr reads a missing chunk as zeros, silently)."""
        for i, key, path in self._chunk_files(name, array, first, stop):
            if not path.is_file():
                c = array.chunks[0]
                raise DamagedArrayError(self.dataset.path, self.id, name, key,
                                        f"(frames {i * c}-{min((i + 1) * c, array.shape[0]) - 1}) is missing")

    def _raise_bad_chunk(self, name: str, array: zarr.Array, exc: BaseException) -> None:
        """Find the first chunk that does not decode and raise `DamagedArrayError` naming it."""
        c = array.chunks[0]
        for i, key, _ in self._chunk_files(name, array):
            try:
                array[i * c : (i + 1) * c]
            except Exception as bad:  # noqa: BLE001 - any decoder's error means this chunk is damaged
                raise DamagedArrayError(self.dataset.path, self.id, name, key,
                                        f"(frames {i * c}-{min((i + 1) * c, array.shape[0]) - 1}) cannot be decoded "
                                        f"({type(bad).__name__}: {str(bad)[:160]})") from exc
        raise DamagedArrayError(self.dataset.path, self.id, name, "", f"cannot be read ({type(exc).__name__}: {str(exc)[:160]})") from exc

    def verify(self, *, decode: bool = True) -> list[DamagedArrayError]:
        """Check every array of the clip: metadata, every chunk present, and (``decode``) every
        chunk decodes (checksum, image codec). Returns the problems found, one per array."""
        problems: list[DamagedArrayError] = []
        names = []
        for folder, dirs, files in os.walk(self._dir):  # like array_names, but a garbled zarr.json is a problem, not a stop
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            here = Path(folder)
            if here == self._dir or "zarr.json" not in files:
                continue
            rel = here.relative_to(self._dir).as_posix()
            try:
                node = _read_node(here)
            except DatasetError as exc:
                problems.append(DamagedArrayError(self.dataset.path, self.id, rel, "", f"cannot be read ({exc})"))
                dirs[:] = []
                continue
            if node is not None and node.get("node_type") == "array":
                names.append(rel)
                dirs[:] = []
        for name in sorted(names):
            try:
                array = self._open_array(name)
                self._check_chunks(name, array)
                if decode:
                    c = array.chunks[0] if array.ndim else 1
                    for i, key, _ in self._chunk_files(name, array):
                        try:
                            array[i * c : (i + 1) * c]
                        except Exception as bad:  # noqa: BLE001
                            raise DamagedArrayError(self.dataset.path, self.id, name, key,
                                                    f"(frames {i * c}-{min((i + 1) * c, array.shape[0]) - 1}) cannot be "
                                                    f"decoded ({type(bad).__name__}: {str(bad)[:160]})") from None
            except DamagedArrayError as exc:
                problems.append(exc)
            except DatasetError as exc:
                problems.append(DamagedArrayError(self.dataset.path, self.id, name, "", f"cannot be opened ({exc})"))
        return problems

    def array_info(self, name: str) -> dict[str, Any]:
        """Shape, dtype, chunk shape and codec of a stored array, without reading it."""
        array = self._open_array(name)
        meta = array.metadata
        codecs = [c.to_dict() for c in meta.codecs]
        return {"name": name, "shape": list(array.shape), "dtype": str(array.dtype), "chunks": list(array.chunks), "codecs": codecs}

    def _open_array(self, name: str) -> zarr.Array:
        parts = _check_name(name, "array name")
        try:
            stat = self._dir.joinpath(*parts, "zarr.json").stat()
        except (FileNotFoundError, NotADirectoryError):
            stat = None
        # a rewritten array is a new folder, so its zarr.json has a new inode: the cache key
        version = None if stat is None else (stat.st_ino, stat.st_mtime_ns)
        cached = self._arrays.get(name)
        if cached is not None and version is not None and cached[0] == version:
            return cached[1]
        if version is None or not self.has_array(name):
            raise DatasetError(
                f"clip {self.id!r} in {self.dataset.path} has no array {name!r}; it has: {', '.join(self.array_names()) or 'none'}"
            )
        try:
            array = zarr.open_array(self.dataset._store, path=f"{self._zpath}/{'/'.join(parts)}", mode="r")
        except Exception as exc:  # noqa: BLE001 - garbled or unreadable metadata
            raise DamagedArrayError(self.dataset.path, self.id, name, "", f"cannot be read ({type(exc).__name__}: {str(exc)[:160]})") from None
        self._arrays[name] = (version, array)
        return array

    def has_array(self, name: str) -> bool:
        """True when the clip has an array of this name."""
        try:
            parts = _check_name(name, "array name")
        except DatasetError:
            return False
        node = _read_node(self._dir.joinpath(*parts))
        return node is not None and node.get("node_type") == "array"

    def array_names(self) -> list[str]:
        """All arrays of the clip as sorted paths, e.g. ``["annotations/depth", "source/rgb"]``."""
        names = []
        for folder, dirs, _ in os.walk(self._dir):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            here = Path(folder)
            node = _read_node(here) if here != self._dir else None
            if node is not None and node.get("node_type") == "array":
                names.append(here.relative_to(self._dir).as_posix())
                dirs[:] = []  # chunk folders below
        return sorted(names)

    def delete(self, prefix: str) -> None:
        """Remove a group or array of the clip, e.g. a step's group ``"render"``.

        Step markers are not touched: clear the step's marker with `clear_step` too (or first).
        Deleting something that does not exist is not an error.
        """
        self.dataset._require_writable()
        target = self._dir.joinpath(*_check_name(prefix, "array or group name"))
        if target.exists():
            trash = target.with_name(f".{target.name}.deleted-{uuid.uuid4().hex}")
            os.rename(target, trash)  # a half-removed array must never be seen as an array
            shutil.rmtree(trash)

    # -- steps --------------------------------------------------------------------------------

    def steps(self) -> dict[str, StepMarker]:
        """The markers of all steps that have one."""
        return {k: StepMarker.model_validate(v) for k, v in self.attrs.get("steps", {}).items()}

    def step(self, step: str) -> StepMarker | None:
        """The marker of one step, or None."""
        marker = self.attrs.get("steps", {}).get(step)
        return None if marker is None else StepMarker.model_validate(marker)

    def mark_step(
        self,
        step: str,
        *,
        key: str,
        status: str = "done",
        reason: str = "",
        seconds: float = 0.0,
        error: dict | None = None,
    ) -> None:
        """Record a step's state. Call it with ``status="done"`` only after all its arrays are written.

        Args:
            step: step name, e.g. ``"render"``.
            key: the step's cache key.
            status: ``done``, ``failed`` or ``running``.
            reason: one line for people, required in spirit for ``failed``.
            seconds: wall time of the step.
            error: for failures, `describe_error` of the exception.
        """
        self.dataset._require_writable()
        _check_name(step, "step name")
        try:
            marker = StepMarker(key=key, status=status, reason=reason, seconds=float(seconds), finished_at=_now(), error=error)
        except ValueError as exc:
            raise DatasetError(f"clip {self.id!r}: bad marker for step {step!r} (status is one of {STEP_STATUSES}): {exc}") from None
        _check_json(marker.model_dump(mode="json"), f"marker of step {step!r}")
        value = marker.model_dump(mode="json")
        _update_group_attrs(
            self.dataset._store, self._dir, self._zpath,
            lambda attrs: {**attrs, "steps": {**attrs.get("steps", {}), step: value}},
        )

    def clear_step(self, step: str) -> None:
        """Remove a step's marker (no error if it has none)."""
        self.dataset._require_writable()

        def drop(attrs: dict[str, Any]) -> dict[str, Any]:
            return {**attrs, "steps": {k: v for k, v in attrs.get("steps", {}).items() if k != step}}

        _update_group_attrs(self.dataset._store, self._dir, self._zpath, drop)


def _parse_codec(spec: str, where: str) -> CodecSpec:
    try:
        return parse_codec(spec)
    except ValueError as exc:
        raise DatasetError(f"{where}: {exc}") from None


def _check_json(value: Any, what: str) -> None:
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{what} must be JSON values (str, number, bool, None, list, dict): {exc}") from None


def _require_group(store: LocalStore, zpath: str) -> None:
    """Make sure a group exists at ``zpath``; another process may be creating it at the same time."""
    try:
        zarr.create_group(store, path=zpath, zarr_format=3, overwrite=False)
    except zarr.errors.ContainsGroupError:
        pass


def _update_group_attrs(store: LocalStore, folder: Path, zpath: str, change) -> None:
    """Re-read a group's attributes under its folder's lock, apply ``change``, write if changed.

    ``change`` returns the whole new attribute dict; it must keep every existing key (zarr
    merges), which all callers do by replacing values such as ``steps`` as a whole.
    """
    with _locked(folder):
        group = zarr.open_group(store, path=zpath, mode="r+")
        current = group.attrs.asdict()
        new = change(dict(current))
        if new != current:
            group.update_attributes(new)
