"""Dask scale-out benchmark (`make bench`): one worker process against two, as an operator runs them.

A `dask scheduler` and one, then two, `dask worker` processes (one thread each) are started as
separate processes on 127.0.0.1, each with `--preload embodiswap.flows.dask_preload` (imports and the
robot loaded at the worker's start, once, as an operator's long-lived workers would have them; on the
scheduler, the modules a task's pickle names; that start is not timed); `embodiswap run --runner
dask --dask-address tcp://...` makes
the same synthetic dataset (EMBODISWAP_BENCH_DASK_CLIPS clips of _FRAMES frames at _SIZE,
default 4 x 24 at 320x240, the issue's setting) on each, against one Prefect server started
before (its start is not timed). The arrays of both runs are compared, bit for bit, with a
threads run of the same arguments. Printed: wall time per run, speed-up (goal: 1.7x on two
cores), the sum of step seconds (the work) and what is left (orchestration, worker start-up,
the flow process's own robot load and the steps that wait on others).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "faults"))
from faultlib import same_arrays  # noqa: E402

CLIPS = int(os.environ.get("EMBODISWAP_BENCH_DASK_CLIPS", 4))
FRAMES = int(os.environ.get("EMBODISWAP_BENCH_DASK_FRAMES", 24))
SIZE = os.environ.get("EMBODISWAP_BENCH_DASK_SIZE", "320x240")
BIN = Path(sys.executable).parent
ACTIONS = ["open", "close", "pour", "cut", "place"]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _args() -> list[str]:
    actions = ACTIONS[: min(CLIPS, 5)]
    per = -(-CLIPS // len(actions))
    return ["--actions", ",".join(actions), "--clips", str(per), "--frames", str(FRAMES), "--size", SIZE, "--seed", "2"]


def _run(out: Path, *extra: str, roles: dict[int, str] | None = None) -> tuple[float, dict, dict[str, float]]:
    """One `embodiswap run`: wall seconds, its JSON summary and the CPU seconds each role spent in it."""
    before = _cpu_by_role(roles or {})
    t0 = time.perf_counter()
    p = subprocess.run([str(BIN / "embodiswap"), "run", "--out", str(out), *_args(), "--json", *extra],
                       capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    after = _cpu_by_role(roles or {})
    assert p.returncode == 0, p.stderr[-3000:]
    return wall, json.loads(p.stdout[p.stdout.index("{"):]), {k: after.get(k, 0.0) - before.get(k, 0.0) for k in after}


def _cpu_by_role(roles: dict[int, str]) -> dict[str, float]:
    """CPU seconds (user + system) so far of every process on the machine, summed by role: the
    cluster's processes by the session their start made (``roles``: session id -> name), the
    Prefect server by its command line, the run itself (this process's finished children), and
    'other' for everything else (this benchmark process and the rest of the machine)."""
    import resource

    import psutil

    out = {"run (flow process)": sum(getattr(resource.getrusage(resource.RUSAGE_CHILDREN), f) for f in ("ru_utime", "ru_stime"))}
    for proc in psutil.process_iter(["pid", "cmdline", "cpu_times"]):
        try:
            sid = os.getsid(proc.info["pid"])
        except OSError:
            continue
        times = proc.info["cpu_times"]
        if times is None:
            continue
        cmd = " ".join(proc.info["cmdline"] or [])
        role = roles.get(sid) or ("prefect server" if "prefect server start" in cmd or "uvicorn" in cmd else "other")
        out[role] = out.get(role, 0.0) + times.user + times.system
    return out


def _cluster(n: int, log_dir: Path) -> tuple[str, list[subprocess.Popen]]:
    port = _free_port()
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                               "--preload", "embodiswap.flows.dask_preload"],
                              stdout=open(log_dir / f"scheduler-{n}.log", "w"), stderr=subprocess.STDOUT, start_new_session=True)]
    time.sleep(5)
    for i in range(n):
        procs.append(subprocess.Popen([str(BIN / "dask"), "worker", f"tcp://127.0.0.1:{port}", "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard", "--preload", "embodiswap.flows.dask_preload"],
                                      stdout=open(log_dir / f"worker-{n}-{i}.log", "w"), stderr=subprocess.STDOUT,
                                      start_new_session=True))
    from distributed import Client

    with Client(f"tcp://127.0.0.1:{port}", timeout=60) as c:
        c.wait_for_workers(n, timeout=180)  # each worker imports the steps and loads the robot first (preload)
    return f"tcp://127.0.0.1:{port}", procs


def _roles(procs: list[subprocess.Popen]) -> dict[int, str]:
    """Session id -> role of a cluster's processes (each was started in a session of its own)."""
    return {p.pid: ("dask scheduler" if i == 0 else "dask workers") for i, p in enumerate(procs)}


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        try:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=30)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(p.pid, signal.SIGKILL)


def _snapshot(tmp_path: Path) -> Path:
    """The package's source folders copied once: the three runs (and the workers) use the same code
    while the working tree may change under them (five people edit it at once)."""
    import shutil

    repo = Path(__file__).resolve().parents[2]
    dest = tmp_path / "snapshot" / "embodiswap"
    for folder in ("flows", "models", "robots", "storage", "tasks"):
        shutil.copytree(repo / folder, dest / folder, ignore=shutil.ignore_patterns("__pycache__"))
    return dest.parent


def test_two_dask_workers_against_one(prefect_server, tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(_snapshot(tmp_path)), os.environ.get("PYTHONPATH")])))
    results = {}
    threads_out = tmp_path / "threads.zarr"
    results["threads (2)"] = _run(threads_out, "--workers", "2")
    # ABBA order (1, 2, 2, 1 workers): a machine whose load drifts (others' jobs) biases neither side
    for i, n in enumerate((1, 2, 2, 1)[: int(os.environ.get("EMBODISWAP_BENCH_DASK_REPEATS", 4))]):
        address, procs = _cluster(n, tmp_path)
        try:
            out = tmp_path / f"dask{n}-{i}.zarr"
            results[f"dask, {n} worker{'s' if n > 1 else ''} #{i}"] = (*_run(out, "--runner", "dask", "--dask-address", address,
                                                                          roles=_roles(procs)), os.getloadavg()[0])
        finally:
            _stop(procs)
        diff = same_arrays(out, threads_out)
        assert not diff, f"dask with {n} workers differs from threads: {diff[:5]}"
    results["threads (2)"] = (*results["threads (2)"], float("nan"))  # its steps run in the flow process
    print(f"\nDask scale-out: {CLIPS} clips x {FRAMES} frames at {SIZE}, one Prefect server, {os.cpu_count()} cores")
    print(f"{'runner':<20} {'wall s':>8} {'step s':>8} {'rest s':>8} {'load 1 min':>10}")
    for name, (wall, summary, _cpu, load) in results.items():
        work = sum(s["seconds"] for c in summary["clips"].values() for s in c["steps"].values())
        workers = 2 if "2 workers" in name or "threads" in name else 1
        print(f"{name:<20} {wall:8.1f} {work:8.1f} {wall - work / workers:8.1f} {load:10.1f}")
    roles = ["dask workers", "run (flow process)", "prefect server", "dask scheduler", "other"]
    print(f"\nCPU seconds during each run, by process ({os.cpu_count()} cores give {os.cpu_count()} CPU s per wall s)")
    print(f"{'runner':<20} " + " ".join(f"{r:>18}" for r in roles) + f" {'CPU / wall':>10}")
    for name, (wall, _summary, cpu, _load) in results.items():
        print(f"{name:<20} " + " ".join(f"{cpu.get(r, 0.0):18.1f}" for r in roles) + f" {sum(cpu.values()) / wall:10.2f}")
    one = np.mean([r[0] for k, r in results.items() if "1 worker" in k])
    two = np.mean([r[0] for k, r in results.items() if "2 workers" in k])
    print(f"speed-up, two workers against one (mean wall): {one / two:.2f}x (goal 1.7x); every dask run's arrays equal "
          "the threads run's bit for bit. 'step s' is the steps' own time (summed), 'rest s' the wall time the steps "
          "do not explain (cluster and flow start, the flow process's robot load, steps waiting on their upstream)")
    # the CPU a two-worker run needs in all (its workers, the flow process, the Prefect server, the
    # scheduler, the rest of the machine) spread over every core is a floor on its wall time, and so
    # one worker's wall over that floor bounds the speed-up on this machine
    floor = np.mean([sum(r[2].values()) / os.cpu_count() for k, r in results.items() if "2 workers" in k])
    print(f"bound on this machine: {one / floor:.2f}x (two-worker runs need {floor * os.cpu_count():.1f} CPU s in all, "
          f"at least {floor:.1f} s of wall on {os.cpu_count()} cores, against one worker's {one:.1f} s of wall)")
    assert np.isfinite(one / two)
