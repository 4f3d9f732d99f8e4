"""PyBullet helpers shared by IK and rendering: a quiet import and quiet URDF loading.

PyBullet prints its build time on import and a warning per link without inertia straight to
the C stdout, which would flood every CLI summary and test log; we silence the file descriptors.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Callable


def _flush_c_stdio() -> None:
    # C printf output sits in libc's buffer when stdout is a pipe; flush it while redirected.
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


_quiet_lock = threading.Lock()
_quiet: dict | None = None
"""The process's one redirection of fds 1 and 2 while any thread is inside `quiet_fds`: its depth,
the (fd, copy of the real descriptor, sink) triples and how far each sink has been handled."""


@contextlib.contextmanager
def quiet_fds(capture: list[str] | None = None, keep: Callable[[str], bool] | None = None):
    """Silence C-level stdout/stderr inside the block; append what was printed to `capture`.

    ``keep``: lines (as printed, newline included) for which it is True are written back to the
    descriptor they were printed on when the block ends, so what other threads printed meanwhile
    (a step's message, a progress bar) is delayed, not lost.

    File descriptors belong to the process, so blocks in several threads at once (two clips'
    steps) share one redirection: the first block in redirects, the last one out restores the
    real descriptors, and each block, as it ends, handles what the sinks took since the last
    block ended (its `keep` decides), up to where a block that keeps nothing and is still open
    began: what is printed while such a block is open is dropped, whichever thread printed it.
    Redirecting per block instead let two overlapping blocks restore each other's sink as
    stdout, and everything printed afterwards was lost.
    """
    global _quiet
    import tempfile

    token = object()
    with _quiet_lock:
        sys.stdout.flush()
        sys.stderr.flush()
        if _quiet is None:
            saved = []
            try:
                for fd in (1, 2):
                    sink = tempfile.TemporaryFile()
                    saved.append((fd, os.dup(fd), sink))
                    os.dup2(sink.fileno(), fd)
            except OSError:  # no real file descriptors (some test runners): just run loudly
                pass
            _quiet = {"depth": 0, "saved": saved, "done": {fd: 0 for fd, _, _ in saved}, "open": {}}
        state = _quiet
        state["depth"] += 1
        start = {fd: os.fstat(sink.fileno()).st_size for fd, _, sink in state["saved"]}
        state["open"][token] = (keep, start)
    try:
        yield
    finally:
        with _quiet_lock:
            _flush_c_stdio()
            del state["open"][token]
            others = list(state["open"].values())
            for fd, copy, sink in state["saved"]:
                end = os.fstat(sink.fileno()).st_size
                if capture is not None:
                    capture.append(_read(sink, start[fd], end))
                done = state["done"][fd]
                # what was printed while a block that keeps nothing is open (still open) is that
                # block's to drop: this block handles only what came before the first such block
                # began. Else the first block out took all of it: a landmarker's block ending inside
                # PyBullet's kept PyBullet's per-link warnings (not MediaPipe's form)
                limit = max(done, min([end] + [s[fd] for k, s in others if k is None]))
                if keep is None:
                    # before this block began, a block still open that keeps lines decides (whole
                    # lines); from its start on, everything is dropped, a line's start too:
                    # PyBullet ends its warnings without a newline ("...:\ntcp"), and that tail,
                    # left to a block that keeps lines, reached the terminal
                    mine = min(max(done, start[fd]), limit)
                    keeper = next((k for k, _ in others if k is not None), None)
                    if keeper is not None:
                        _write_back(copy, _whole_lines(os.pread(sink.fileno(), mine - done, done)), keeper)
                    state["done"][fd] = limit
                    continue
                raw = os.pread(sink.fileno(), limit - done, done)
                if others:
                    # another block is still open: a line one of its threads is half-way through
                    # printing ("INFO: " written, the rest not yet) waits for a later block, so
                    # `keep` sees it whole
                    raw = _whole_lines(raw)
                state["done"][fd] = done + len(raw)
                _write_back(copy, raw, keep)
            state["depth"] -= 1
            if state["depth"] == 0:
                for fd, copy, sink in state["saved"]:
                    os.dup2(copy, fd)
                    os.close(copy)
                    sink.close()
                _quiet = None


def _whole_lines(raw: bytes) -> bytes:
    """`raw` up to its last line end (newline or carriage return): a line's unfinished start is cut."""
    return raw[:max(raw.rfind(b"\n"), raw.rfind(b"\r")) + 1]


def _write_back(fd: int, raw: bytes, keep: Callable[[str], bool]) -> None:
    """Write the lines of `raw` that `keep` keeps to the real descriptor `fd`."""
    kept = "".join(line for line in raw.decode(errors="replace").splitlines(keepends=True) if keep(line))
    if kept:
        os.write(fd, kept.encode())


def _read(sink, a: int, b: int) -> str:
    # pread: the sink's file offset is shared with fds 1 and 2, which other threads write through
    return os.pread(sink.fileno(), max(0, b - a), a).decode(errors="replace")


def pybullet():
    """The pybullet module, imported without its banner."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with quiet_fds():
        import pybullet as pb
    return pb


def load_urdf(pb, client: int, path: str, **kw) -> int:
    """loadURDF without the per-link warnings; raises a clear error if PyBullet refuses the file."""
    with quiet_fds():
        body = pb.loadURDF(path, physicsClientId=client, **kw)
    return body
