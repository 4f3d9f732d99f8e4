"""`embodiswap dashboard` as a user starts it: its own Prefect server, the flow server, the Rerun
viewer and the app; `GET /` and `GET /api/datasets` over HTTP; one Ctrl-C stops everything."""

from __future__ import annotations

import json
import os
import time
import urllib.request

import psutil
import pytest

from embodiswap.storage.dataset import Dataset


def _get(url: str) -> tuple[int, str]:
    with urllib.request.urlopen(url, timeout=30) as r:
        return r.status, r.read().decode()


@pytest.mark.slow
def test_dashboard_serves_and_one_ctrl_c_stops_everything(tmp_path, start_dashboard, dataset_factory):
    root = tmp_path / "dash"
    root.mkdir()
    dataset_factory(root / "kitchen.zarr", {"c000": {"action": "open"}, "c001": {"action": "pour"}})
    Dataset.create(root / "empty.zarr")
    env = {k: v for k, v in os.environ.items() if k not in ("PREFECT_API_URL",)}
    env["PREFECT_HOME"] = str(tmp_path / "prefect-home")  # a Prefect server of its own, like a user's first start
    d = start_dashboard(root, env, tmp_path / "dashboard.log")
    d.wait_ready()
    log = d.log()
    for line in (f"EmbodiSwap dashboard: http://127.0.0.1:{d.port}/", f"Prefect UI:           http://127.0.0.1:{d.prefect_port}",
                 f"Rerun web viewer:     http://127.0.0.1:{d.viewer_port}/"):
        assert line in log, log

    status, html = _get(d.url + "/")
    assert status == 200 and 'href="/datasets/kitchen"' in html and 'href="/datasets/empty"' in html
    status, body = _get(d.url + "/api/datasets")
    names = {x["name"]: x for x in json.loads(body)}
    assert set(names) == {"kitchen", "empty"} and names["kitchen"]["clips"] == 2
    assert _get(f"http://127.0.0.1:{d.prefect_port}/api/health")[0] == 200
    assert _get(f"http://127.0.0.1:{d.viewer_port}/")[0] == 200

    # A run in flight when Ctrl-C comes: its flow-run process must go too.
    req = urllib.request.Request(d.url + "/api/runs", method="POST", headers={"Content-Type": "application/json"},
                                 data=json.dumps({"out": "inflight", "actions": ["open"], "frames": "8", "size": "160x120"}).encode())
    with urllib.request.urlopen(req, timeout=60) as r:
        run = json.loads(r.read())
    assert run["dataset"] == "inflight" and run["url"].startswith(f"http://127.0.0.1:{d.prefect_port}/runs/flow-run/")
    deadline = time.time() + 120
    while time.time() < deadline:
        state = json.loads(_get(d.url + "/api/datasets/inflight")[1])["run"]["state"]
        if state == "Running" and (root / "inflight.zarr").is_dir():
            break
        time.sleep(0.5)
    else:
        raise AssertionError(f"the run did not start: {state}\n{(root / '.dashboard/logs/flows.log').read_text()[-3000:]}")

    # Everything listens on 127.0.0.1 only.
    ports = {d.port, d.viewer_port, d.prefect_port}
    below = d.descendants()
    pids = {d.proc.pid} | {p.pid for p in below}
    listening = [c for c in psutil.net_connections("tcp") if c.status == psutil.CONN_LISTEN and c.pid in pids]
    assert {c.laddr.port for c in listening} >= ports
    assert all(c.laddr.ip == "127.0.0.1" for c in listening if c.laddr.port in ports), listening
    # the Prefect server, the flow server, the viewer, and the flow run's process below the flow server
    assert len(below) >= 4, [p.cmdline() for p in below]

    assert d.interrupt() == 0, d.log()
    assert not d.left_behind(below), f"left behind: {d.left_behind(below)}"
    taken = [p for p in ports if not _free(p)]
    assert not taken, f"ports still taken: {taken}"
    assert "stopped" in d.log()


def _free(port: int) -> bool:
    """Nothing listens on the port and a server could bind it again (as servers do, SO_REUSEADDR:
    the connections our requests made may linger in TIME_WAIT, which is no process)."""
    import socket

    if any(c.laddr.port == port for c in psutil.net_connections("tcp") if c.status == psutil.CONN_LISTEN):
        return False
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True
