"""`embodiswap dashboard`: the Prefect server, the flow server, the Rerun web viewer and the web
app, started together and stopped together.

The Prefect server (unless `PREFECT_API_URL` names one) and the flow server are child processes,
each in its own process group, so the terminal's Ctrl-C reaches only this process, which then
stops them one by one, the last started first: SIGTERM to its group, a wait, SIGKILL to what is
left of the group, and at the end a sweep over every descendant it saw (a flow run's own workers
included). The Rerun web viewer is the wheel's binary, a child too, bound like the app to
`--host`. The web app is uvicorn in the main thread.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

from embodiswap.flows.viewer import viewer_argv  # noqa: F401  (shared with `embodiswap inspect --serve`)


class StartError(RuntimeError):
    """A part of the stack did not start; the message names it, its log and the fix."""


def port_free(host: str, port: int) -> bool:
    """True when nothing listens on host:port (so we may bind it)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def wait_http(url: str, timeout_s: float, proc: subprocess.Popen | None = None) -> bool:
    """Poll `url` until it answers 200; False on timeout or when `proc` exits first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return True
        except OSError:
            pass
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.3)
    return False


@dataclass
class Children:
    """Child processes, each the leader of its own process group, stopped together."""

    procs: list[tuple[str, subprocess.Popen]] = field(default_factory=list)
    seen: dict[int, float] = field(default_factory=dict)
    """Every descendant seen (pid -> start time), for the last sweep."""

    def start(self, name: str, argv: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
        log.parent.mkdir(parents=True, exist_ok=True)
        from embodiswap.flows.prefect_env import die_with_parent_preexec

        with open(log, "ab") as out:
            # a SIGKILLed dashboard takes its servers with it (parent-death signal, Linux)
            proc = subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True, preexec_fn=die_with_parent_preexec())
        self.procs.append((name, proc))
        return proc

    def remember_descendants(self) -> None:
        """Note every process below this one (flow runs and their workers come and go)."""
        import psutil

        for p in psutil.Process().children(recursive=True):
            try:
                self.seen[p.pid] = p.create_time()
            except psutil.Error:
                pass

    def stop(self, timeout_s: float = 15.0) -> None:
        """Stop the children one by one, the last started first, then every descendant seen.

        In that order the flow server still reaches the Prefect server while it shuts down
        (it pauses its deployment), and nothing waits on a server that is already gone.
        """
        import psutil

        self.remember_descendants()
        for _, proc in reversed(self.procs):
            _signal_group(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                pass
            _signal_group(proc.pid, signal.SIGKILL)  # what is left of its group (a flow run's workers)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL is not ignored
                pass
        left = []
        for pid, created in self.seen.items():
            try:
                p = psutil.Process(pid)
                if p.create_time() == created:
                    p.kill()
                    left.append(p)
            except psutil.Error:
                pass
        psutil.wait_procs(left, timeout=5)
        self.procs.clear()


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _raise_interrupt(signum, frame):  # SIGTERM (docker stop) stops the stack like Ctrl-C
    raise KeyboardInterrupt


def run_dashboard(host: str, port: int, data_root: Path, prefect_port: int, viewer_port: int,
                  log=print, serve_flows: bool = True, prefect_ui_url: str | None = None,
                  allow_network: tuple[str, ...] = ()) -> int:
    """Start the stack, serve the app until Ctrl-C (or SIGTERM), then stop everything it started.

    With `serve_flows=False` no flow server is started here: another process serves the
    deployment (the Docker compose file's `worker` service). `prefect_ui_url` is where the
    browser reaches Prefect's UI when that is not the API's own address (behind Docker).
    """
    data_root = Path(data_root).expanduser().resolve()
    data_root.mkdir(parents=True, exist_ok=True)
    state = data_root / ".dashboard"
    signal.signal(signal.SIGTERM, _raise_interrupt)
    for what, p, flag in (("the dashboard", port, "--port"), ("the Rerun viewer", viewer_port, "--viewer-port")):
        if not port_free(host, p):
            raise StartError(f"port {p} for {what} is in use: choose another with {flag}")
    children = Children()
    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1"}
    env.setdefault("PREFECT_HOME", str(state / "prefect"))
    try:
        api_url = os.environ.get("PREFECT_API_URL")
        if api_url:
            if not wait_http(api_url.rstrip("/") + "/health", 10):
                raise StartError(f"PREFECT_API_URL={api_url} does not answer: start that server, or unset PREFECT_API_URL "
                                 "and the dashboard starts its own")
            ui_url = api_url.rstrip("/").removesuffix("/api")
        else:
            if not port_free("127.0.0.1", prefect_port):
                raise StartError(f"port {prefect_port} for the Prefect server is in use: choose another with --prefect-port, "
                                 f"or set PREFECT_API_URL=http://127.0.0.1:{prefect_port}/api to use the server there")
            log(f"starting the Prefect server (SQLite in {env['PREFECT_HOME']}) ...")
            server_log = state / "logs" / "prefect-server.log"
            proc = children.start("prefect server", [str(Path(sys.executable).parent / "prefect"), "server", "start",
                                  "--host", "127.0.0.1", "--port", str(prefect_port)],
                                  {**env, "PREFECT_UI_ENABLED": "true", "PREFECT_API_URL": ""}, server_log)
            api_url = f"http://127.0.0.1:{prefect_port}/api"
            if not wait_http(api_url + "/health", 180, proc):
                raise StartError(f"the Prefect server did not start; see {server_log}")
            ui_url = f"http://127.0.0.1:{prefect_port}"
        ui_url = (prefect_ui_url or ui_url).rstrip("/")
        env["PREFECT_API_URL"] = api_url
        os.environ["PREFECT_API_URL"] = api_url
        # Runs are picked up within the poll interval (Prefect's default is 10 s).
        env.setdefault("PREFECT_RUNNER_POLL_FREQUENCY", "2")
        flows_log = state / "logs" / "flows.log"
        flows = None
        if serve_flows:
            flows = children.start("flow server", [sys.executable, "-m", "embodiswap.flows.dashboard.deployment",
                                                   "--data-root", str(data_root)], env, flows_log)
        from prefect.settings import PREFECT_API_URL, temporary_settings

        with temporary_settings(updates={PREFECT_API_URL: api_url}):
            if flows is not None:
                _wait_deployment(flows, flows_log)
            viewer_log = state / "logs" / "rerun-viewer.log"
            local = _local_host(host)
            viewer = children.start("rerun viewer", viewer_argv(host, viewer_port, f"http://{local}:{port}/"), env, viewer_log)
            if not wait_http(f"http://{local}:{viewer_port}/", 60, viewer):
                raise StartError(f"the Rerun web viewer did not start on port {viewer_port}; see {viewer_log}")
            children.remember_descendants()
            _serve_app(host, port, data_root, ui_url, viewer_port, log, children, tuple(allow_network))
    except KeyboardInterrupt:
        pass
    finally:
        log("stopping ...")
        children.stop()
        log("stopped")
    return 0


def _local_host(host: str) -> str:
    """The address to reach a server bound to `host` from this machine."""
    return "127.0.0.1" if host in ("0.0.0.0", "::", "") else host


def _wait_deployment(flows: subprocess.Popen, flows_log: Path, timeout_s: float = 120) -> None:
    import asyncio

    from embodiswap.flows.dashboard.runs import deployment_ready

    deadline = time.monotonic() + timeout_s
    while not asyncio.run(deployment_ready()):
        if flows.poll() is not None:
            raise StartError(f"the flow server exited ({flows.returncode}); see {flows_log}")
        if time.monotonic() > deadline:
            raise StartError(f"the flow server did not register its deployment in {timeout_s:.0f} s; see {flows_log}")
        time.sleep(0.5)


def allowed_hosts(host: str) -> tuple[str, ...]:
    """The Host names a POST may carry: the bound address and this machine's loopback names; a
    wildcard bind (0.0.0.0) allows any (the same-origin check still applies)."""
    if host in ("0.0.0.0", "::", ""):
        return ()
    return tuple(dict.fromkeys((host, "127.0.0.1", "localhost", "::1")))


def _serve_app(host: str, port: int, data_root: Path, ui_url: str, viewer_port: int, log, children: Children,
               allow_network: tuple[str, ...] = ()) -> None:
    import threading

    import uvicorn

    from embodiswap.flows.dashboard.app import DashboardConfig, create_app

    app = create_app(DashboardConfig(data_root=data_root, prefect_ui_url=ui_url, viewer_port=viewer_port,
                                     allowed_hosts=allowed_hosts(host), allow_network=allow_network))
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning", access_log=False))
    shown = _local_host(host)

    def announce() -> None:
        while not server.started and not server.should_exit:
            time.sleep(0.1)
        if server.started:
            log(f"EmbodiSwap dashboard: http://{shown}:{port}/")
            log(f"Prefect UI:           {ui_url}/")
            log(f"Rerun web viewer:     http://{shown}:{viewer_port}/")
            log(f"data root:            {data_root}")
            log("Ctrl-C stops everything")
        while not server.should_exit:  # note the flow runs' processes for the last sweep
            children.remember_descendants()
            time.sleep(2)

    threading.Thread(target=announce, daemon=True, name="announce").start()
    server.run()
