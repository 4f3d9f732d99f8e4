"""Fixtures of the dashboard tests: a data root with small datasets written through storage."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.storage.dataset import ClipAttrs, Dataset


def make_dataset(path, clips: dict[str, dict], frames: int = 4, size=(32, 24)):
    """A dataset whose clips carry source and composite frames and the given step markers.

    `clips` maps clip id -> {"action": ..., "steps": {step: (status, reason)}}.
    """
    ds = Dataset.create(path, attrs={"robot": "ur10_2f85", "pipeline": {"robot": "ur10_2f85", "render": {"feather_px": 0}}})
    W, H = size
    for cid, spec in clips.items():
        attrs = ClipAttrs(source="synthetic", action=spec.get("action", "open"), hand="right", fps=10.0,
                          K=[[30.0, 0, W / 2], [0, 30.0, H / 2], [0, 0, 1]], size=(W, H), num_frames=frames)
        clip = ds.create_clip(cid, attrs)
        t = np.arange(frames, dtype=np.uint8)[:, None, None, None]
        clip.write_array("source/rgb", np.broadcast_to(t * 40, (frames, H, W, 3)).copy())
        comp = np.zeros((frames, H, W, 3), np.uint8)
        comp[..., 0] = 200  # red: tells composite from source in a decoded thumbnail
        clip.write_array("composite/rgb", comp)
        for step, (status, reason) in spec.get("steps", {}).items():
            clip.mark_step(step, key="k", status=status, reason=reason, seconds=0.5)
    return ds


@pytest.fixture()
def dataset_factory():
    """`make_dataset` as a fixture, for tests that build their own datasets."""
    return make_dataset


@pytest.fixture()
def data_root(tmp_path):
    """A data root with two datasets: `kitchen` (one clip done, one failed) and `empty` (no clips)."""
    from embodiswap.tasks.dag import STEP_NAMES

    root = tmp_path / "root"
    root.mkdir()
    done = {s: ("done", "") for s in STEP_NAMES}
    failed = {**{s: ("done", "") for s in STEP_NAMES[:6]}, "ik": ("failed", "IK did not converge on frame 3")}
    make_dataset(root / "kitchen.zarr", {"c000": {"action": "open", "steps": done},
                                          "c001": {"action": "pour", "steps": failed}})
    Dataset.create(root / "empty.zarr")
    return root


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_is_free(port: int) -> bool:
    import socket

    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def alive(procs) -> list:
    """The processes of `procs` (psutil) still running (zombies, already dead, count as gone)."""
    import psutil

    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.Error:
            pass
    return out


class DashboardProcess:
    """`embodiswap dashboard` started as a subprocess (its own session, like a terminal's job)."""

    def __init__(self, data_root, env: dict, log_path) -> None:
        import subprocess
        import sys
        from pathlib import Path

        self.port, self.viewer_port, self.prefect_port = free_port(), free_port(), free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = log_path
        self._log = open(log_path, "w")
        exe = str(Path(sys.executable).parent / "embodiswap")
        self.proc = subprocess.Popen(
            [exe, "dashboard", "--port", str(self.port), "--data-root", str(data_root), "--viewer-port",
             str(self.viewer_port), "--prefect-port", str(self.prefect_port)],
            env=env, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)

    def log(self) -> str:
        return self.log_path.read_text()

    def wait_ready(self, timeout_s: float = 150) -> None:
        import time

        deadline = time.time() + timeout_s
        while "Ctrl-C stops everything" not in self.log():
            if self.proc.poll() is not None or time.time() > deadline:
                raise AssertionError(f"the dashboard did not start:\n{self.log()}")
            time.sleep(0.5)

    def left_behind(self, below: list) -> list[str]:
        """Descriptions of the processes of `below` still alive."""
        return [f"{p.pid} {' '.join(p.cmdline())[:120]}" for p in alive(below)]

    def descendants(self) -> list:
        import psutil

        return psutil.Process(self.proc.pid).children(recursive=True)

    def interrupt(self, timeout_s: float = 60) -> int:
        """Ctrl-C (SIGINT to the process, as a terminal sends it) and wait; returns the exit status."""
        import signal

        self.proc.send_signal(signal.SIGINT)
        rc = self.proc.wait(timeout=timeout_s)
        self._log.close()
        return rc

    def kill(self) -> None:
        """Last resort after a failed test: SIGKILL the command and everything below it."""
        import os
        import signal

        import psutil

        if self.proc.poll() is not None:
            return
        below = self.descendants()
        os.killpg(self.proc.pid, signal.SIGKILL)
        for p in below:
            try:
                p.kill()
            except psutil.Error:
                pass
        self.proc.wait()


@pytest.fixture()
def start_dashboard():
    """Start `embodiswap dashboard` subprocesses; any still running at the end are killed."""
    started: list[DashboardProcess] = []

    def start(data_root, env: dict, log_path) -> DashboardProcess:
        d = DashboardProcess(data_root, env, log_path)
        started.append(d)
        return d

    yield start
    for d in started:
        d.kill()
