"""Prefect with no setup, and without its noise in the user's terminal.

Where `PREFECT_API_URL` is set, flows report to that server; otherwise Prefect starts its
embedded (ephemeral) server. Prefect's own log lines and the embedded server's tracebacks go
to a log file (`<dataset>.logs/prefect.log`) unless the user asks for them (`--verbose`).
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

PR_SET_PDEATHSIG = 1
"""prctl option: the signal the kernel sends a process when the thread that forked it exits (Linux)."""


def set_parent_death_signal(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (prctl through ctypes).

    Call it in a child (a ``preexec_fn``). Linux only; returns False where it is not available.
    The signal follows the *thread* that forked the child, so only fork from a thread that lives
    as long as the parent (the main thread); `watch_parent` covers the rest.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def die_with_parent_preexec():
    """A ``preexec_fn`` for children that must not outlive this process, or None off the main thread."""
    if sys.platform != "linux" or threading.current_thread() is not threading.main_thread():
        return None
    return set_parent_death_signal


def watch_parent(parent_pid: int, interval_s: float = 1.0, grace_s: float = 10.0) -> threading.Thread:
    """A daemon thread that stops this process (SIGTERM to itself, then exit) once ``parent_pid``
    is no longer its parent: the watchdog behind the parent-death signal (any thread, any OS)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(interval_s)
        os.kill(os.getpid(), signal.SIGTERM)  # uvicorn shuts down cleanly on it
        time.sleep(grace_s)
        os._exit(1)

    t = threading.Thread(target=watch, name="watch-parent", daemon=True)
    t.start()
    return t


def guard_embedded_server() -> None:
    """Make Prefect's embedded (ephemeral) API server die with this process, SIGKILL included.

    Prefect starts it as ``python -m uvicorn ...`` and stops it at exit, which a SIGKILL skips:
    it then kept listening on 127.0.0.1. Here it is started as ``python -m
    embodiswap.flows.prefect_env guard PID ...`` instead: the same uvicorn, in a process that
    has the parent-death signal (when started from the main thread) and a watchdog on its parent.
    """
    from prefect.server.api import server as srv

    cls = srv.SubprocessASGIServer
    if getattr(cls._run_uvicorn_command, "_embodiswap_guarded", False):
        return
    original = cls._run_uvicorn_command

    def run_guarded(self):
        import subprocess

        real_popen = subprocess.Popen
        parent = os.getpid()
        preexec = die_with_parent_preexec()

        def popen(args, **kw):
            if list(args[:3]) == [sys.executable, "-m", "uvicorn"]:
                args = [sys.executable, "-m", "embodiswap.flows.prefect_env", "guard", str(parent), *args[3:]]
                if preexec is not None:
                    kw.setdefault("preexec_fn", preexec)
            return real_popen(args, **kw)

        srv.subprocess = _PopenProxy(popen)
        try:
            return original(self)
        finally:
            srv.subprocess = subprocess

    run_guarded._embodiswap_guarded = True
    cls._run_uvicorn_command = run_guarded


class _PopenProxy:
    """The `subprocess` module as Prefect's server module sees it, with one Popen replaced (only
    that module's global is swapped, for the one call, so no other code sees it)."""

    def __init__(self, popen) -> None:
        import subprocess

        self._subprocess, self.Popen = subprocess, popen

    def __getattr__(self, name: str):
        return getattr(self._subprocess, name)


@contextmanager
def shared_api_for_workers(runner: str, startup_timeout_s: int = 120) -> Iterator[str | None]:
    """Dask workers report their task runs to the flow's own Prefect API.

    With ``PREFECT_API_URL`` set, that server is used by the flow and by the workers (Prefect
    serializes its settings with each task). Without it, a Dask run starts the embedded server
    here, before the flow, and hands its URL to the workers the same way (and, through the
    environment, to the processes of a local cluster), instead of each worker starting a server
    of its own. Workers on other machines cannot reach this 127.0.0.1 server: give the run and the
    workers one ``PREFECT_API_URL`` (README "Scale-out").
    """
    url = os.environ.get("PREFECT_API_URL")
    if runner != "dask" or url:
        yield url
        return
    from prefect.server.api.server import SubprocessASGIServer
    from prefect.settings import PREFECT_API_URL, temporary_settings

    guard_embedded_server()
    server = SubprocessASGIServer()
    server.start(timeout=startup_timeout_s)
    os.environ["PREFECT_API_URL"] = server.api_url
    try:
        with temporary_settings(updates={PREFECT_API_URL: server.api_url}):
            yield server.api_url
    finally:
        os.environ.pop("PREFECT_API_URL", None)


EMBEDDED_SERVER_STARTUP_S = 180
"""How long a run waits for its embedded Prefect server to start (Prefect's own default is 20 s).
Measured here: 53 s for the first start on a fresh database (its migrations), 15-20 s for later
starts with a busy machine, when two kitchen runs in a row failed at Prefect's 20 s."""

SERVER_START_FAILED = "Timed out while attempting to connect to ephemeral Prefect API server"
"""The start of Prefect's message when the embedded server did not come up in time."""


def server_start_message(exc: BaseException) -> str | None:
    """Our words for an embedded Prefect server that did not start, else None."""
    if not (isinstance(exc, RuntimeError) and SERVER_START_FAILED in str(exc)):
        return None
    timeout = os.environ.get("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "20")
    return (f"the embedded Prefect server did not start within {timeout} s (a busy machine, or a first start "
            "that creates its database)\n  fix: run the same command again (finished steps are kept), set "
            "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS higher, or start one with `prefect server start` "
            "and set PREFECT_API_URL to it")


def quiet_prefect(log_file: Path | None, verbose: bool = False) -> None:
    """Call before importing prefect: silence analytics and route Prefect's logs to a file."""
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", str(EMBEDDED_SERVER_STARTUP_S))
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("DO_NOT_TRACK", "1")
    # native libraries' own loggers (MediaPipe's glog/absl, TensorFlow Lite)
    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    if not os.environ.get("PREFECT_API_URL"):
        os.environ.setdefault("PREFECT_UI_ENABLED", "false")
    if verbose:
        os.environ["EMBODISWAP_VERBOSE"] = "1"  # native libraries' log lines too (models.hands.mediapipe)
        if not os.environ.get("PREFECT_API_URL"):
            guard_embedded_server()
        return
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    # the embedded server's own services log harmless shutdown races ("database is locked",
    # "Error flushing events") as tracebacks; keep them out of the terminal
    os.environ.setdefault("PREFECT_SERVER_LOGGING_LEVEL", "CRITICAL")
    import prefect  # noqa: F401  (sets up Prefect's logging, which we then redirect)

    if not os.environ.get("PREFECT_API_URL"):  # the embedded server will be started: it dies with us
        guard_embedded_server()

    handler: logging.Handler
    if log_file is not None:
        log_file.parent.mkdir(parents=True, exist_ok=True)
        handler = _LogFile(log_file)
    else:
        handler = logging.NullHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    for name in ("prefect", "asyncio", "sqlalchemy", "uvicorn", "docket", "httpx", ""):
        lg = logging.getLogger(name)
        for h in list(lg.handlers):
            if isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler):
                lg.removeHandler(h)
        lg.addHandler(handler)
        if name:
            lg.propagate = False


class _LogFile(logging.FileHandler):
    """Prefect's log file; a record that cannot be written (the disk is full) is dropped quietly
    instead of printing logging's "--- Logging error ---" traceback to the terminal: the run's own
    error says the disk is full."""

    def handleError(self, record: logging.LogRecord) -> None:  # noqa: N802 - logging's name
        pass


def task_runner(kind: str, workers: int, address: str | None = None):
    """The task runner for a run: threads, or Dask (a local cluster of worker processes, or an address).

    Prefect's ProcessPoolTaskRunner is not offered: its workers cannot reach the embedded
    (ephemeral) API server and time out; Dask's workers run the same tasks in processes.
    """
    if kind == "threads":
        from prefect.task_runners import ThreadPoolTaskRunner

        return ThreadPoolTaskRunner(max_workers=workers)
    if kind == "dask":
        try:
            from prefect_dask import DaskTaskRunner
        except ImportError as exc:
            raise SystemExit(f"--runner dask needs prefect-dask: pip install 'embodiswap[dask]' ({exc})") from exc
        if address:
            return DaskTaskRunner(address=address)
        return DaskTaskRunner(cluster_kwargs={"n_workers": workers, "threads_per_worker": 1, "processes": True,
                                              "dashboard_address": None})
    raise ValueError(f"unknown runner {kind!r}; known: threads, dask")


def _guard_main(argv: list[str]) -> None:
    """``python -m embodiswap.flows.prefect_env guard PARENT_PID UVICORN_ARGS...``: uvicorn in this
    process, stopped when PARENT_PID is no longer its parent."""
    watch_parent(int(argv[0]))
    sys.argv = ["uvicorn", *argv[1:]]
    from uvicorn.main import main as uvicorn_main

    uvicorn_main()


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "guard":
        _guard_main(sys.argv[2:])
    else:
        sys.exit("usage: python -m embodiswap.flows.prefect_env guard PARENT_PID UVICORN_ARGS...")
