"""Prefect with no setup, and without its noise in the user's terminal.

Where `PREFECT_API_URL` is set, flows report to that server; otherwise Prefect starts its
embedded (ephemeral) server. Prefect's own log lines and the embedded server's tracebacks go
to a log file (`<dataset>.logs/prefect.log`) unless the user asks for them (`--verbose`).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path


def quiet_prefect(log_file: Path | None, verbose: bool = False) -> None:
    """Call before importing prefect: silence analytics and route Prefect's logs to a file."""
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("DO_NOT_TRACK", "1")
    # native libraries' own loggers (MediaPipe's glog/absl, TensorFlow Lite)
    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    if not os.environ.get("PREFECT_API_URL"):
        os.environ.setdefault("PREFECT_UI_ENABLED", "false")
    if verbose:
        return
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    # the embedded server's own services log harmless shutdown races ("database is locked",
    # "Error flushing events") as tracebacks; keep them out of the terminal
    os.environ.setdefault("PREFECT_SERVER_LOGGING_LEVEL", "CRITICAL")
    import prefect  # noqa: F401  (sets up Prefect's logging, which we then redirect)

    handler: logging.Handler
    if log_file is not None:
        log_file.parent.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(log_file)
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
