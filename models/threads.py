"""Frame work shared by threads, for the CPU backends whose work runs in native code that lets
Python's lock go (OpenCV's GrabCut and inpainting, MediaPipe's landmarker): each inference or
GrabCut runs on one core, so on a machine with idle cores a clip's frames go that much faster."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")

CPU_WORKERS = max(1, min(2, os.cpu_count() or 1))
"""Threads a backend runs its frames on by default (`default_workers`). Two, not more: two clips'
steps, or a Dask worker's tasks, often run at once already, each with its own threads. The
measured gains on this 2-core machine are in the README (segment and detector threads)."""

WORKERS_ENV = "EMBODISWAP_CPU_WORKERS"
"""Set to a whole number to change `CPU_WORKERS` (1: every frame in the step's own thread)."""


def default_workers() -> int:
    """The threads a backend built now runs its frames on: `WORKERS_ENV` if set, else `CPU_WORKERS`."""
    value = os.environ.get(WORKERS_ENV, "").strip()
    if not value:
        return CPU_WORKERS
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"{WORKERS_ENV} must be a whole number of at least 1 (threads per step), not {value!r}")
    return n


def resolve_workers(workers: int | None) -> int:
    """A backend's `workers` option: at least 1, or None for `default_workers()`."""
    if workers is None:
        return default_workers()
    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, not {workers!r}")
    return int(workers)


def thread_map(fn: Callable[[T], R], items: Iterable[T], workers: int | None = None) -> list[R]:
    """[fn(x) for x in items], in order, on `workers` threads (default `default_workers()`; 1, or
    a single item, runs in the calling thread). The first error is raised, after the rest finish."""
    items = list(items)
    n = default_workers() if workers is None else int(workers)
    if n <= 1 or len(items) < 2:
        return [fn(x) for x in items]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=min(n, len(items)), thread_name_prefix="embodiswap-frames") as pool:
        return list(pool.map(fn, items))
