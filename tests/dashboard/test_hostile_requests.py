"""A corpus of hostile requests against the dashboard: traversal, symlinks at every level,
encoded names, NUL bytes, long names, cross-origin posts, network settings from the web. Each
must get a 4xx (never a 500, never data from outside the data root)."""

from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient

from embodiswap.flows.dashboard.app import DashboardConfig, create_app, same_origin_problem

SECRET = "outside-secret"


@pytest.fixture()
def hostile(data_root, dataset_factory, tmp_path):
    """The data root of the other tests, plus links that lead out of it at each level."""
    outside = tmp_path / "outside"
    outside.mkdir()
    dataset_factory(outside / "secret.zarr", {SECRET: {"action": "open"}})
    (outside / "note.txt").write_text(SECRET)
    (outside / "c000.rrd").write_text(SECRET)  # what the recordings link would serve
    kitchen = data_root / "kitchen.zarr"
    os.symlink(outside / "secret.zarr", data_root / "evil.zarr")  # dataset level
    # clip level: another dataset whose clip folder is a link to the outside clip
    dataset_factory(data_root / "linked.zarr", {"c0": {"action": "open"}})
    os.symlink(outside / "secret.zarr" / "clips" / SECRET, data_root / "linked.zarr" / "clips" / "c9")
    # array level and file level inside two more datasets
    dataset_factory(data_root / "arrays.zarr", {"c0": {"action": "open"}})
    src = data_root / "arrays.zarr" / "clips" / "c0" / "composite"
    os.rename(src, data_root / "arrays.zarr" / "clips" / "c0" / ".composite-moved")
    os.symlink(outside / "secret.zarr" / "clips" / SECRET / "composite", src)
    dataset_factory(data_root / "files.zarr", {"c0": {"action": "open"}})
    rgb = data_root / "files.zarr" / "clips" / "c0" / "source" / "rgb"
    chunk = sorted(rgb.glob("c.*"))[0]
    chunk.unlink()
    os.symlink(sorted((outside / "secret.zarr" / "clips" / SECRET / "source" / "rgb").glob("c.*"))[0], chunk)
    os.symlink(outside, data_root / "kitchen.rrd")  # the recordings folder
    app = create_app(DashboardConfig(data_root=data_root, prefect_ui_url=None, viewer_port=9999, prefect=False,
                                     allowed_hosts=("testserver", "127.0.0.1", "localhost")))
    with TestClient(app) as c:
        yield c, kitchen


LONG = "c" * 300
SAME = {"origin": "http://testserver"}
CASES = [
    # (method, url, extra: {"json"|"data"|"headers"}, why)
    ("GET", "/api/datasets/..%2F..%2Fetc", {}, "encoded traversal, dataset"),
    ("GET", "/api/datasets/%2e%2e", {}, "encoded dot-dot"),
    ("GET", "/api/datasets/kit%00chen", {}, "NUL in a dataset name"),
    ("GET", f"/api/datasets/{'d' * 300}", {}, "long dataset name"),
    ("GET", "/api/datasets/evil", {}, "dataset folder is a symlink out"),
    ("GET", "/datasets/evil", {}, "dataset page through a symlink"),
    ("GET", "/api/datasets/kitchen/clips/..%2F..%2F..%2Foutside", {}, "encoded traversal, clip"),
    ("GET", f"/api/datasets/kitchen/clips/{LONG}", {}, "clip id over 255 characters"),
    ("GET", f"/datasets/kitchen/clips/{LONG}", {}, "clip page, long id"),
    ("GET", "/api/datasets/kitchen/clips/c%00", {}, "NUL in a clip id"),
    ("GET", "/api/datasets/kitchen/clips/%2e", {}, "clip id '.'"),
    ("GET", "/api/datasets/kitchen/clips/caf%C3%A9%F0%9F%98%80", {}, "unicode clip id"),
    ("GET", "/api/datasets/linked/clips/c9", {}, "clip folder is a symlink out"),
    ("GET", "/api/datasets/linked", {}, "dataset summary with a clip linked out"),
    ("GET", "/api/datasets/arrays/clips/c0", {}, "array folder is a symlink out"),
    ("GET", "/api/datasets/arrays/clips/c0/frames/composite/0.jpg", {}, "frame through an array symlink"),
    ("GET", "/api/datasets/files/clips/c0/frames/source/0.jpg", {}, "frame through a chunk-file symlink"),
    ("GET", "/files/kitchen/c000.rrd", {}, "recordings folder is a symlink out"),
    ("GET", "/api/datasets/kitchen/clips/c000/frames/source/99999999999.jpg", {}, "frame index out of range"),
    ("GET", "/api/datasets/kitchen/clips/c000/frames/..%2F..%2Fx/0.jpg", {}, "encoded traversal, frame kind"),
    ("POST", "/api/datasets/linked/resume", {"headers": SAME}, "resume into a clip linked out"),
    ("POST", "/api/datasets/files/retry-failed", {"headers": SAME}, "retry into a chunk linked out"),
    ("POST", "/api/runs", {"json": {"out": "new1"}, "headers": {"origin": "http://evil.example"}}, "cross-origin JSON post"),
    ("POST", "/new", {"data": {"out": "new2"}, "headers": {"origin": "null"}}, "form post from an opaque origin"),
    ("POST", "/new", {"data": {"out": "new3"}, "headers": {"referer": "http://evil.example/page"}}, "cross-site Referer"),
    ("POST", "/api/datasets/kitchen/resume", {"headers": {"origin": "http://127.0.0.1:1"}}, "other port, same host"),
    ("POST", "/api/train", {"json": {}, "headers": {"origin": "https://evil.example"}}, "cross-origin training post"),
    ("POST", "/api/runs", {"json": {"out": "new4"}, "headers": {"host": "evil.example:8765", "origin": "http://evil.example:8765"}},
     "DNS rebinding (Host not served)"),
    ("POST", "/api/runs", {"json": {"out": "new5", "runner": "dask", "dask_address": "tcp://10.0.0.1:8786"}, "headers": SAME},
     "dask_address from the web"),
    ("POST", "/new", {"data": {"out": "new6", "runner": "dask", "dask_address": "tcp://10.0.0.1:8786"}, "headers": SAME},
     "dask_address from the form"),
    ("POST", "/api/runs", {"json": {"out": "x" * 300}, "headers": SAME}, "long dataset name in a post"),
    ("POST", "/api/runs", {"json": {"out": "../outside"}, "headers": SAME}, "traversal in a post"),
]


@pytest.mark.parametrize("method,url,extra,why", CASES, ids=[c[3] for c in CASES])
def test_hostile_request_gets_a_4xx_and_nothing_from_outside(hostile, tmp_path, method, url, extra, why):
    client, _ = hostile
    before = sorted(p.name for p in (tmp_path / "outside" / "secret.zarr" / "clips" / SECRET).rglob("*"))
    r = client.request(method, url, **extra)
    assert 400 <= r.status_code < 500, (why, r.status_code, r.text[:300])
    assert SECRET not in r.text, why
    after = sorted(p.name for p in (tmp_path / "outside" / "secret.zarr" / "clips" / SECRET).rglob("*"))
    assert after == before, f"{why}: something was written outside the data root"


def test_the_corpus_is_large_enough():
    assert len(CASES) >= 20


def test_same_origin_posts_and_plain_gets_pass():
    assert same_origin_problem("POST", {"host": "127.0.0.1:8765", "origin": "http://127.0.0.1:8765"}) is None
    assert same_origin_problem("POST", {"host": "127.0.0.1:8765"}) is None  # curl: no Origin, no Referer
    assert same_origin_problem("GET", {"host": "x", "origin": "http://evil.example"}) is None
    assert same_origin_problem("POST", {"host": "127.0.0.1:8765", "origin": "http://127.0.0.1:8765"},
                               ("evil.example",)) is not None


def test_an_allowed_dask_address_passes_the_network_check(data_root):
    app = create_app(DashboardConfig(data_root=data_root, prefect_ui_url=None, viewer_port=None, prefect=False,
                                     allow_network=("tcp://10.0.0.1:8786",)))
    with TestClient(app) as c:
        r = c.post("/api/runs", json={"out": "n", "runner": "dask", "dask_address": "tcp://10.0.0.1:8786"})
    assert r.status_code == 409 and "Prefect" in r.text  # past the network check; no Prefect here
