"""The clip page's boundary editor: its page section and its JSON API (saving into boundaries.json)."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from embodiswap.flows.dashboard.app import DashboardConfig, create_app
from embodiswap.storage import boundaries as B
from embodiswap.storage.dataset import ClipAttrs, Dataset

T = 12


@pytest.fixture()
def editor(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    ds = Dataset.create(root / "kit.zarr")
    K = [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]]
    clip = ds.create_clip("c0", ClipAttrs(source="test", action="open", hand="right", fps=30.0, K=K, size=(64, 48), num_frames=T))
    clip.write_array("source/rgb", np.full((T, 48, 64, 3), 90, np.uint8))
    app = create_app(DashboardConfig(data_root=root, prefect_ui_url=None, viewer_port=None, prefect=False))
    with TestClient(app) as c:
        yield c, root / "kit.zarr"


def test_the_clip_page_has_the_editor(editor):
    client, _ = editor
    html = client.get("/datasets/kit/clips/c0").text
    assert 'id="boundary"' in html and 'data-api="/api/datasets/kit/clips/c0/boundary"' in html
    assert html.count('data-t="') == T and "<kbd>Enter</kbd> save" in html
    js = client.get("/static/app.js").text
    assert "setupBoundary" in js and '"ArrowRight"' in js


def test_save_read_and_clear_a_boundary(editor):
    client, ds = editor
    url = "/api/datasets/kit/clips/c0/boundary"
    assert client.get(url).json() == {"dataset": "kit", "clip": "c0", "boundary": None, "num_frames": T, "hand": "right"}
    r = client.post(url, json={"start": 2, "end": 9, "hand": "left"})
    assert r.status_code == 200, r.text
    assert r.json()["boundary"]["start"] == 2 and r.json()["boundary"]["origin"] == "manual"
    saved = B.load(ds).clips["c0"]
    assert (saved.start, saved.end, saved.hand) == (2, 9, "left")
    assert client.get(url).json()["boundary"]["end"] == 9
    bad = client.post(url, json={"start": 3, "end": T})
    assert bad.status_code == 422 and f"frames 0..{T - 1}" in bad.json()["error"]
    assert client.post(url, json={"start": "x", "end": 3}).status_code == 422
    assert client.post(url, json={"start": 1, "end": 3, "hand": "both"}).status_code == 422
    assert B.load(ds).clips["c0"].end == 9  # refused changes left the file as it was
    assert client.post(url, json={"clear": True}).json()["boundary"] is None and B.load(ds).clips == {}
    assert client.get("/api/datasets/kit/clips/nope/boundary").status_code == 404
    assert client.get("/api/datasets/..%2Fx/clips/c0/boundary").status_code in (400, 404)
