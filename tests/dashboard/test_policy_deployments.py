"""The policy's deployments for real: `embodiswap dashboard` serves `embodiswap-train/dashboard` and
`embodiswap-evaluate/dashboard` beside the dataset flow; a dataset, a training and an evaluation are
started through the JSON API and run as Prefect flow runs; the Policy page then shows the table."""

from __future__ import annotations

import json
import os
import time
import urllib.error
import urllib.request

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]


def _call(url: str, method: str = "GET", body: dict | None = None) -> tuple[int, dict]:
    req = urllib.request.Request(url, method=method, data=None if body is None else json.dumps(body).encode(),
                                 headers={"content-type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def _wait_final(get, what: str, d, timeout_s: float = 240) -> dict:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        run = get()
        if run and run.get("final"):
            return run
        time.sleep(1)
    logs = d.data_root / ".dashboard" / "logs" / "flows.log"
    raise AssertionError(f"{what} did not end in {timeout_s} s:\n{logs.read_text()[-4000:] if logs.exists() else d.log()}")


def test_train_and_evaluate_run_as_deployments(tmp_path, prefect_server, start_dashboard):
    root = tmp_path / "root"
    root.mkdir()
    d = start_dashboard(root, dict(os.environ), tmp_path / "dashboard.log")
    d.data_root = root
    d.wait_ready()
    api = d.url + "/api"
    st, run = _call(api + "/runs", "POST", {"out": "d", "source": "synthetic", "actions": ["open"], "clips": 3,
                                            "frames": "16", "size": "96x72", "seed": 1})
    assert st == 200, run
    assert _wait_final(lambda: _call(api + "/datasets/d")[1].get("run"), "the dataset run", d)["state"] == "Completed"

    st, run = _call(api + "/train", "POST", {"data": "d", "action": "open", "out": "m", "backbone": "vjepa-tiny",
                                             "probe_dim": 64, "threads": 1, "settings": {"epochs": 2, "batch_size": 8}})
    assert st == 200 and run["url"].startswith(prefect_server.removesuffix("/api")), run
    # A second training of the same folder while the first is active is refused.
    again = _call(api + "/train", "POST", {"data": "d", "action": "open", "out": "m", "backbone": "vjepa-tiny"})
    assert again[0] == 409 and "model:m already has a run in progress" in again[1]["error"], again
    run = _wait_final(lambda: (_call(api + "/models/m")[1] or {}).get("run") if (root / "m").is_dir() else None, "training", d)
    assert run["state"] == "Completed" and "mode:train" in run["tags"], run
    m = _call(api + "/models/m")[1]
    assert (m["epochs_done"], m["finished"], m["weights"], m["evaluated"]) == (2, True, "random weights", False)

    st, run = _call(api + "/models/m/evaluate", "POST")
    assert st == 200 and run["mode"] == "evaluate", run
    time.sleep(1)
    run = _wait_final(lambda: _call(api + "/models/m")[1]["run"], "evaluation", d)
    assert run["state"] == "Completed" and "mode:evaluate" in run["tags"], run
    m = _call(api + "/models/m")[1]
    assert m["evaluated"] and m["eval"]["weights"] == "random weights" and m["eval"]["data_kind"] == "synthetic"
    rows = m["evaluation"]["tables"][0]["rows"]
    assert [r[0] for r in rows] == ["vjepa-tiny (ours)", "no motion", "train mean"]
    html = urllib.request.urlopen(d.url + "/policy", timeout=60).read().decode()
    assert "<td>vjepa-tiny (ours)</td>" in html and "random weights, synthetic data" in html

    below = d.descendants()
    assert d.interrupt() == 0, d.log()
    assert not d.left_behind(below), d.left_behind(below)
