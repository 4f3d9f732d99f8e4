"""PyBullet helpers shared by IK and rendering: a quiet import and quiet URDF loading.

PyBullet prints its build time on import and a warning per link without inertia straight to
the C stdout, which would flood every CLI summary and test log; we silence the file descriptors.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable


def _flush_c_stdio() -> None:
    # C printf output sits in libc's buffer when stdout is a pipe; flush it while redirected.
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def quiet_fds(capture: list[str] | None = None, keep: Callable[[str], bool] | None = None):
    """Silence C-level stdout/stderr inside the block; append what was printed to `capture`.

    ``keep``: lines (as printed, newline included) for which it is True are written back to the
    descriptor they were printed on when the block ends, so what other threads printed meanwhile
    (a step's message, a progress bar) is delayed, not lost.
    """
    import tempfile

    sys.stdout.flush()
    sys.stderr.flush()
    saved = []
    try:
        for fd in (1, 2):
            sink = tempfile.TemporaryFile()
            saved.append((fd, os.dup(fd), sink))
            os.dup2(sink.fileno(), fd)
    except OSError:  # no real file descriptors (some test runners): just run loudly
        pass
    try:
        yield
    finally:
        _flush_c_stdio()
        for fd, copy, sink in saved:
            os.dup2(copy, fd)
            os.close(copy)
            sink.seek(0)
            text = sink.read().decode(errors="replace")
            sink.close()
            if capture is not None:
                capture.append(text)
            kept = "".join(line for line in text.splitlines(keepends=True) if keep(line)) if keep else ""
            if kept:
                os.write(fd, kept.encode())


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
