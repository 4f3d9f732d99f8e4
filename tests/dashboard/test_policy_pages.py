"""The dashboard's Policy section through FastAPI's test client: model folders listed with their
honesty words, the evaluation table rendered from eval.md, the training form validated by
TrainRequest/TrainSettings, path escapes refused, and the deployments started with checked paths.

The model folder is made of the files `embodiswap train` and `embodiswap evaluate` write, by the
same functions (the loss plot, the Table I markdown, the honesty words) on numbers made here, so
no training runs in this file."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient

from embodiswap.flows.dashboard.app import DashboardConfig, create_app
from embodiswap.flows.dashboard.policy import EVALUATE_DEPLOYMENT, TRAIN_DEPLOYMENT, parse_eval_markdown
from embodiswap.flows.policy import honesty, plot_losses
from embodiswap.models.policy.metrics import errors_with_baselines, table_markdown
from embodiswap.storage.policy_data import PolicyRunDir

torch.set_num_threads(1)


def make_model_folder(path: Path, data: Path, epochs: int = 3, evaluated: bool = True) -> None:
    """A trained model folder as `embodiswap train` (and `evaluate`) leave it: vjepa-tiny, random weights, synthetic data."""
    run = PolicyRunDir(path)
    run.create()
    words = honesty(False, True, {"c0": "synthetic", "c1": "synthetic"})
    run.write_json(run.split, {"action": "open", "seed": 0, "fraction": 0.2, "train": ["c0"], "held_out": ["c1"],
                               "skipped": {}, "sources": {"c0": "synthetic", "c1": "synthetic"}})
    run.write_json(run.config, {"format": "embodiswap-policy-run/1", "synthetic": True, "honesty": words,
                                "request": {"data": str(data), "action": "open", "out": str(path), "backbone": "vjepa-tiny"},
                                "settings": {"epochs": epochs, "batch_size": 8, "seed": 0},
                                "policy": {"pretrained": False, "weights": None}})
    history = {"steps_per_epoch": 2, "step_loss": list(np.linspace(1.0, 0.5, 2 * epochs)),
               "epochs": [{"epoch": e + 1, "train_l1": 1.0 - 0.1 * e, "held_out_l1": 1.1 - 0.1 * e} for e in range(epochs)]}
    run.write_json(run.history, history)
    plot_losses(history, run.loss_png, "vjepa-tiny")
    run.save_torch(run.model, {"epoch": epochs})
    run.write_json(run.summary, {"epochs": epochs, "honesty": words})
    if evaluated:
        rng = np.random.default_rng(0)
        target = rng.normal(size=(6, 9)).astype(np.float32)
        results = {"open": errors_with_baselines(target + 0.1, target, rng.normal(size=(5, 9)).astype(np.float32))}
        table = table_markdown(results, "vjepa-tiny", False, True)
        run.eval_md.write_text(f"# Evaluation: vjepa-tiny, action open ({words})\n\n{table}\n\n"
                               "Held-out clips (split by clip, never by frame): c1; 6 frames. <script>alert(1)</script>\n")


@pytest.fixture()
def root(data_root):
    make_model_folder(data_root / "m-open", data_root / "kitchen.zarr")
    make_model_folder(data_root / "m-fresh", data_root / "kitchen.zarr", epochs=1, evaluated=False)
    (data_root / "not-a-model").mkdir()
    (data_root / ".hidden").mkdir()
    (data_root / ".hidden" / "config.json").write_text("{}")
    return data_root


class FakeStarter:
    """Records what the app asks Prefect to start (only the starting is replaced: the real path
    through `arun_deployment` is covered by the browser test of dashboard_run)."""

    def __init__(self):
        self.calls = []

    async def __call__(self, deployment, parameters, tags):
        self.calls.append((deployment, parameters, tags))
        return {"id": f"run-{len(self.calls)}", "state": "Scheduled", "url": None}


@pytest.fixture()
def starter():
    return FakeStarter()


@pytest.fixture()
def client(root, starter):
    app = create_app(DashboardConfig(data_root=root, prefect=False), policy_starter=starter)
    with TestClient(app) as c:
        yield c


def test_models_are_listed_with_weights_and_epochs(client):
    models = {m["name"]: m for m in client.get("/api/models").json()}
    assert set(models) == {"m-open", "m-fresh"}  # no plain folder, hidden folder or dataset
    m = models["m-open"]
    assert (m["action"], m["backbone"], m["weights"], m["synthetic"]) == ("open", "vjepa-tiny", "random weights", True)
    assert (m["epochs_done"], m["epochs_planned"], m["finished"], m["dataset"]) == (3, 3, True, "kitchen")
    assert m["final_train_l1"] == pytest.approx(0.8) and m["evaluated"] and not models["m-fresh"]["evaluated"]
    png = client.get(m["loss_png"])
    assert png.status_code == 200 and png.headers["content-type"] == "image/png" and png.content[:4] == b"\x89PNG"
    detail = client.get("/api/models/m-open").json()
    assert detail["summary"]["epochs"] == 3 and detail["evaluation"]["tables"][0]["header"] == ["predictor", "open"]
    assert client.get("/api/models/nothing").status_code == 404


def test_policy_page_renders_the_evaluation_table(client):
    r = client.get("/policy")
    assert r.status_code == 200
    html = r.text
    assert 'href="/policy"' in html  # in the navigation
    assert 'id="model-m-open"' in html and 'id="model-m-fresh"' in html
    assert "random weights" in html and "synthetic data" in html and "RANDOM" in html
    assert '<table class="eval">' in html and "<th>predictor</th>" in html and "<td>vjepa-tiny (ours)</td>" in html
    assert "<td>no motion</td>" in html and "<td>train mean</td>" in html
    assert 'src="/files/models/m-open/loss.png"' in html
    assert 'action="/policy/models/m-open/evaluate"' in html
    # eval.md is text: nothing in it is rendered as HTML
    assert "<script>alert(1)</script>" not in html and "&lt;script&gt;" in html


def test_eval_markdown_table_parsing():
    md = table_markdown({"open": errors_with_baselines(np.zeros((2, 9)), np.ones((2, 9)), np.ones((3, 9)))}, "b", True, False)
    t = parse_eval_markdown("# Evaluation: b\n\n" + md)
    assert t["title"] == "Evaluation: b" and len(t["tables"]) == 1
    rows = t["tables"][0]["rows"]
    assert [r[0] for r in rows] == ["b (ours)", "no motion", "train mean"]  # the |---| line is no row
    assert rows[0][1].startswith("1.732 / ") and "pretrained; data: real" in t["notes"][0]


def test_train_form_is_generated_from_the_models(client):
    html = client.get("/policy/train").text
    assert 'name="data"' in html and '<option value="kitchen"' in html and '<option value="empty"' in html
    for name in ("out", "action", "backbone", "random_weights", "held_out", "settings.epochs", "settings.batch_size", "settings.train"):
        assert f'name="{name}"' in html, name
    assert "Backbone name" in html  # help text is the field's docstring


@pytest.mark.parametrize("form, message", [
    ({"data": "kitchen", "action": "open"}, "out: a model folder name is required"),
    ({"data": "kitchen", "action": "open", "out": "../escape"}, "not valid"),
    ({"data": "kitchen", "action": "open", "out": "/tmp/escape"}, "not valid"),
    ({"data": "kitchen", "action": "open", "out": "x.zarr"}, "not valid"),
    ({"data": "../kitchen", "action": "open", "out": "m"}, "dataset name"),
    ({"data": "nope", "action": "open", "out": "m"}, "does not exist"),
    ({"data": "kitchen", "action": "open", "out": "m", "checkpoint": "../w.pth"}, "'..'"),
    ({"data": "kitchen", "action": "open", "out": "m", "settings.epochs": "0"}, "epochs"),
    ({"data": "kitchen", "action": "open", "out": "m", "held_out": "lots"}, "held_out"),
    ({"data": "kitchen", "action": "open", "out": "m", "backbone": "nonet"}, "unknown backbone 'nonet'"),
])
def test_train_form_errors(client, starter, form, message):
    r = client.post("/policy/train", data=form)
    assert r.status_code == 400 and 'id="form-error"' in r.text
    assert message in r.text.replace("&#39;", "'"), r.text[:2000]
    assert starter.calls == []


def test_train_form_starts_the_deployment(client, starter, root):
    r = client.post("/policy/train", data={"data": "kitchen", "action": "open", "out": "m-new", "backbone": "vjepa-tiny",
                                           "settings.epochs": "2", "random_weights": "on"}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/policy?run=run-1")
    (deployment, params, tags), = starter.calls
    assert deployment == TRAIN_DEPLOYMENT and tags[0] == "model:m-new"
    assert params["request"]["data"] == str(root.resolve() / "kitchen.zarr")
    assert params["request"]["out"] == str(root.resolve() / "m-new") and params["request"]["random_weights"] is True
    assert params["settings"]["epochs"] == 2 and params["settings"]["batch_size"] == 32  # the rest keep the defaults
    assert 'id="started"' in client.get(r.headers["location"]).text


def test_api_train_and_evaluate(client, starter, root):
    r = client.post("/api/train", json={"data": "kitchen", "action": "pour", "out": "m2", "settings": {"epochs": 1}})
    assert r.status_code == 200 and r.json()["model"] == "m2" and r.json()["id"] == "run-1"
    assert starter.calls[0][0] == TRAIN_DEPLOYMENT and starter.calls[0][1]["request"]["action"] == "pour"
    bad = client.post("/api/train", json={"data": "kitchen", "action": "pour", "out": "m2", "settings": {"epochs": 0}})
    assert bad.status_code == 422 and "epochs" in bad.json()["error"] and len(starter.calls) == 1
    r = client.post("/api/models/m-open/evaluate")
    assert r.status_code == 200 and r.json()["mode"] == "evaluate"
    assert starter.calls[1] == (EVALUATE_DEPLOYMENT, {"data": str(root.resolve() / "kitchen.zarr"),
                                                      "model_dir": str(root.resolve() / "m-open")},
                                ["model:m-open", "mode:evaluate"])
    r = client.post("/policy/models/m-fresh/evaluate", follow_redirects=False)
    assert r.status_code == 303 and starter.calls[2][1]["model_dir"].endswith("m-fresh")
    assert client.post("/api/models/not-a-model/evaluate").status_code == 422


def test_evaluate_refuses_a_dataset_outside_the_root(client, starter, root, tmp_path):
    make_model_folder(root / "m-out", tmp_path / "elsewhere.zarr")
    r = client.post("/api/models/m-out/evaluate")
    assert r.status_code == 422 and "not a dataset under the data root" in r.json()["error"] and starter.calls == []
    assert client.get("/api/models/m-out").json()["dataset"] is None


TRAVERSALS = ["../secret", "..%2fsecret", "%2e%2e%2fsecret", "%2e%2e", "..%2F..%2Fetc", "%2Fetc%2Fpasswd",
              "m-open%2F..%2F..%2Fsecret", ".hidden", "%00", "a%5c..%5csecret", "kitchen.zarr", "linked"]


@pytest.mark.parametrize("name", TRAVERSALS)
def test_no_path_outside_the_root_through_the_policy_urls(client, starter, root, tmp_path, name):
    make_model_folder(tmp_path / "secret", root / "kitchen.zarr")
    (tmp_path / "secret" / "loss.png").write_bytes(b"SECRET")
    os.symlink(tmp_path / "secret", root / "linked")
    for method, url in (("get", f"/api/models/{name}"), ("get", f"/files/models/{name}/loss.png"),
                        ("post", f"/api/models/{name}/evaluate"), ("post", f"/policy/models/{name}/evaluate")):
        r = getattr(client, method)(url)
        assert r.status_code in (400, 404, 405, 422), (url, r.status_code)
        assert b"SECRET" not in r.content, url
    assert "linked" not in {m["name"] for m in client.get("/api/models").json()}
    assert starter.calls == []


def test_path_errors_are_clear_messages(client):
    r = client.get("/api/models/.hidden")
    assert r.status_code == 400 and "model folder name '.hidden' is not valid" in r.json()["error"]
    r = client.post("/api/models/..%2Fsecret/evaluate")
    assert r.status_code in (400, 404)
    r = client.get("/files/models/not-a-model/loss.png")
    assert r.status_code == 404 and "has no loss curve yet" in r.json()["error"]


def test_starting_without_prefect_is_refused(root):
    with TestClient(create_app(DashboardConfig(data_root=root, prefect=False))) as c:
        r = c.post("/api/train", json={"data": "kitchen", "action": "open", "out": "m3"})
        assert r.status_code == 409 and "no Prefect API" in r.json()["error"]
        assert c.post("/api/models/m-open/evaluate").status_code == 409
        assert c.get("/policy").status_code == 200
