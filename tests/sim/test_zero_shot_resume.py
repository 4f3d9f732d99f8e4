"""`embodiswap zero-shot` end to end at toy size, then resumed: nothing retrains, only new trials run."""

import json
import subprocess
import sys

import pytest

ARGS = ["--actions", "open", "--clips", "3", "--frames", "12", "--size", "128x96", "--epochs", "1", "--batch-size", "8",
        "--device", "cpu", "--json"]


def _run(out, *extra):
    cmd = [sys.executable, "-m", "embodiswap.flows.cli", "zero-shot", "--out", str(out), *ARGS, *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


@pytest.mark.slow
def test_zero_shot_runs_and_resumes(tmp_path):
    out = tmp_path / "zs"
    first = _run(out, "--trials", "1")
    for key in ("composited", "human", "scripted", "no-motion"):
        r = first[key]["open"]
        assert set(r) >= {"success_rate", "successes", "trials"} and r["trials"] == 1
    assert first["scripted"]["open"]["successes"] == 1 and first["no-motion"]["open"]["successes"] == 0
    assert (out / "table.md").read_text().count("| ") > 8 and (out / "success.png").stat().st_size > 1000
    assert "random weights" in (out / "table.md").read_text()
    models = {p: p.stat().st_mtime_ns for p in (out / "models").glob("*/model.pt")}
    assert len(models) == 2
    for model in models:  # the labels' look-ahead (open: 0.2 s) travels with the model to the closed loop
        assert json.loads((model.parent / "config.json").read_text())["lookahead_s"] == pytest.approx(0.2)
    trials = sorted((out / "rollouts").rglob("*.json"))
    assert len(trials) == 4
    # a second run with more trials: the models stay, the old trials stay, only the new ones run
    second = _run(out, "--trials", "2")
    assert {p: p.stat().st_mtime_ns for p in models} == models
    after = sorted((out / "rollouts").rglob("*.json"))
    assert len(after) == 8 and set(trials) <= set(after)
    assert second["scripted"]["open"]["trials"] == 2
    assert second["forecasting"] == first["forecasting"]
    # another recipe in the same folder retrains its models (the folder is the experiment's own)
    _run(out, "--trials", "1", "--epochs", "2")
    assert all(p.stat().st_mtime_ns != t for p, t in models.items())
    assert all(json.loads((p.parent / "config.json").read_text())["settings"]["epochs"] == 2 for p in models)
