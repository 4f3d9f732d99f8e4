"""The dashboard's pages and JSON API, and the data-root guard, through FastAPI's test client."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from embodiswap.flows.dashboard.app import DashboardConfig, create_app
from embodiswap.flows.dashboard.forms import FormError, form_fields, request_from_payload
from embodiswap.flows.dashboard.paths import DataRoot, OutsideDataRoot


@pytest.fixture()
def client(data_root):
    app = create_app(DashboardConfig(data_root=data_root, prefect_ui_url=None, viewer_port=9999, prefect=False))
    with TestClient(app) as c:
        yield c


def test_index_lists_datasets(client):
    r = client.get("/")
    assert r.status_code == 200
    html = r.text
    assert 'href="/datasets/kitchen"' in html and 'href="/datasets/empty"' in html
    assert "1 failed" in html and "1 done" in html


def test_api_datasets_json(client):
    r = client.get("/api/datasets")
    assert r.status_code == 200
    items = {d["name"]: d for d in r.json()}
    assert set(items) == {"kitchen", "empty"}
    k = items["kitchen"]
    assert k["clips"] == 2 and k["clip_states"] == {"done": 1, "failed": 1, "partial": 0}
    assert k["per_action"] == {"open": {"done": 1, "failed": 0, "partial": 0}, "pour": {"done": 0, "failed": 1, "partial": 0}}
    assert items["empty"]["clips"] == 0


def test_dataset_detail_failures_and_settings(client):
    d = client.get("/api/datasets/kitchen").json()
    assert d["exists"] and d["failures"] == [{"clip": "c001", "step": "ik", "reason": "IK did not converge on frame 3"}]
    assert d["settings"]["render"]["feather_px"] == 0
    assert d["per_step"]["ik"] == {"done": 1, "failed": 1, "pending": 0}
    page = client.get("/datasets/kitchen").text
    assert "IK did not converge on frame 3" in page and "feather_px" in page
    assert 'id="retry-failed"' in page and 'id="resume"' in page


def test_clip_page_and_frames(client):
    page = client.get("/datasets/kitchen/clips/c000")
    assert page.status_code == 200
    assert "/frames/source/0.jpg" in page.text and "/frames/composite/3.jpg" in page.text
    r = client.get("/api/datasets/kitchen/clips/c000/frames/composite/2.jpg?w=16")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert img.shape == (12, 16, 3) and abs(int(img[..., 0].mean()) - 200) < 8 and img[..., 1].mean() < 8
    src = client.get("/api/datasets/kitchen/clips/c000/frames/source/3.jpg").content
    assert abs(int(cv2.imdecode(np.frombuffer(src, np.uint8), cv2.IMREAD_COLOR).mean()) - 120) < 6
    assert client.get("/api/datasets/kitchen/clips/c000/frames/source/4.jpg").status_code == 404
    assert client.get("/api/datasets/kitchen/clips/c000/frames/depth/0.jpg").status_code == 404
    steps = {s["step"]: s for s in client.get("/api/datasets/kitchen/clips/c001").json()["steps"]}
    assert steps["ik"]["status"] == "failed" and steps["ik"]["seconds"] == 0.5 and steps["render"]["status"] == "pending"


def test_recording_served_with_cors_for_the_viewer_only(client, data_root):
    folder = data_root / "kitchen.rrd"
    folder.mkdir()
    (folder / "c000.rrd").write_bytes(b"RRF2-test")
    r = client.get("/files/kitchen/c000.rrd", headers={"Origin": "http://127.0.0.1:9999"})
    assert r.status_code == 200 and r.content == b"RRF2-test"
    assert r.headers["access-control-allow-origin"] == "http://127.0.0.1:9999"
    other = client.get("/files/kitchen/c000.rrd", headers={"Origin": "http://evil.example:8080"})
    assert "access-control-allow-origin" not in other.headers
    assert client.get("/files/kitchen/c001.rrd").status_code == 404


TRAVERSALS = ["../secret", "..%2fsecret", "%2e%2e%2fsecret", "%2e%2e/secret", "..%2F..%2Fetc%2Fpasswd",
              "%2Fetc%2Fpasswd", "kitchen%2F..%2F..%2Fsecret", ".hidden", "%00", "a%5c..%5csecret"]


@pytest.fixture()
def outside(tmp_path, data_root, dataset_factory):
    """A dataset outside the data root, and symlinks inside the root that point at it."""
    secret = dataset_factory(tmp_path / "secret.zarr", {"s000": {"action": "cut"}})
    os.symlink(secret.path, data_root / "linked.zarr")
    (tmp_path / "secret.rrd").mkdir()
    (tmp_path / "secret.rrd" / "s000.rrd").write_bytes(b"SECRET")
    os.symlink(tmp_path / "secret.rrd", data_root / "kitchen.rrd")  # kitchen's recordings lead outside
    (tmp_path / "video.mp4").write_bytes(b"x")
    os.symlink(tmp_path / "video.mp4", data_root / "video.mp4")
    return secret


@pytest.mark.parametrize("name", TRAVERSALS)
def test_no_path_outside_the_root_through_urls(client, outside, name):
    for url in (f"/api/datasets/{name}", f"/datasets/{name}", f"/api/datasets/{name}/clips/s000",
                f"/api/datasets/{name}/clips/s000/frames/source/0.jpg", f"/files/{name}/s000.rrd",
                f"/api/datasets/kitchen/clips/{name}", f"/files/kitchen/{name}.rrd"):
        r = client.get(url)
        assert r.status_code in (400, 404, 405), (url, r.status_code)
        assert b"SECRET" not in r.content and "s000" not in r.text.replace(name, ""), url


def test_symlinks_out_of_the_root_are_refused(client, outside):
    assert "linked" not in {d["name"] for d in client.get("/api/datasets").json()}
    for url in ("/api/datasets/linked", "/datasets/linked", "/api/datasets/linked/clips/s000/frames/source/0.jpg"):
        assert client.get(url).status_code == 400, url
    # kitchen.rrd is a symlink to a folder outside: its recordings are not served
    (outside.path.parent / "secret.rrd" / "c000.rrd").write_bytes(b"SECRET")
    r = client.get("/files/kitchen/c000.rrd")
    assert r.status_code == 400 and b"SECRET" not in r.content


def test_absolute_and_parent_paths_refused_by_the_root(data_root):
    root = DataRoot(data_root)
    for bad in ("/etc/passwd", "../x", "a/../../x", "a\\..\\x", "", "x\x00y"):
        with pytest.raises(OutsideDataRoot):
            root.resolve(bad)
    for bad in ("../kitchen", "/kitchen", "a/b", ".dashboard", "..", "a..b", "kitchen/"):
        with pytest.raises(OutsideDataRoot):
            root.dataset_path(bad)
    assert root.dataset_path("kitchen") == (data_root / "kitchen.zarr").resolve()


def test_form_is_generated_from_the_run_request():
    from embodiswap.flows.requests import RunRequest
    from embodiswap.models.registry import BACKENDS, backend_names

    fields = {f.name: f for f in form_fields()}
    for name in RunRequest.model_fields:
        if name not in ("backend", "only_failed"):
            assert name in fields, name
    assert fields["source"].choices == ("synthetic", "video", "existing", "epic", "manifest")
    assert fields["actions"].kind == "checkboxes" and "pour" in fields["actions"].choices
    for stage in BACKENDS:
        assert fields[f"backend.{stage}"].choices[1:] == tuple(backend_names(stage))
    assert "clips per action" in fields["clips"].help
    assert "ur10_2f85" in fields["robot"].suggestions


def test_form_validation_uses_the_cli_model(data_root, outside):
    root = DataRoot(data_root)
    req = request_from_payload({"out": "new", "actions": ["open"], "clips": "2", "frames": "8", "size": "160x120",
                                "backend": ["inpaint=opencv"]}, root)
    assert req.out == str((data_root / "new.zarr").resolve()) and req.clips == 2
    assert req.backend_choices()["inpaint"] == "opencv"
    cases = {
        "size": ({"out": "n", "size": "big"}, "size"),
        "actions": ({"out": "n", "actions": ["juggle"]}, "juggle"),
        "clips": ({"out": "n", "clips": "zero"}, "clips"),
        "backend": ({"out": "n", "backend": ["hands=nope"]}, "nope"),
        "source": ({"out": "n", "source": "video"}, "--video"),
        "out": ({"out": "../escape"}, "not valid"),
        "abs video": ({"out": "n", "source": "video", "video": "/etc/passwd"}, "relative"),
        "dotdot video": ({"out": "n", "source": "video", "video": "../video.mp4"}, "'..'"),
        "symlinked video": ({"out": "n", "source": "video", "video": "video.mp4"}, "symlink"),
        "urdf outside": ({"out": "n", "robot": "/tmp/robot.urdf"}, "relative"),
        "extra field": ({"out": "n", "shell": "rm -rf /"}, "shell"),
    }
    for what, (payload, needle) in cases.items():
        with pytest.raises(FormError) as info:
            request_from_payload(payload, root)
        assert needle in str(info.value), (what, str(info.value))


def test_a_robot_spec_in_the_root_may_not_name_a_urdf_outside_it(data_root, tmp_path):
    import json

    root = DataRoot(data_root)
    (tmp_path / "elsewhere.urdf").write_text("<robot name='x'/>")
    (data_root / "robot.json").write_text(json.dumps({"urdf": str(tmp_path / "elsewhere.urdf")}))
    with pytest.raises(FormError) as info:
        request_from_payload({"out": "n", "robot": "robot.json"}, root)
    assert "robot spec's URDF" in str(info.value) and "outside the data root" in str(info.value)
    (data_root / "arm.urdf").write_text("<robot name='x'/>")
    (data_root / "robot.json").write_text(json.dumps({"urdf": "arm.urdf"}))  # beside it: fine
    assert request_from_payload({"out": "n", "robot": "robot.json"}, root).robot == str((data_root / "robot.json").resolve())
    # nor search for its meshes outside it
    (data_root / "robot.json").write_text(json.dumps({"urdf": "arm.urdf", "package_paths": [str(tmp_path)]}))
    with pytest.raises(FormError, match="robot spec's package path 1 .* is outside the data root"):
        request_from_payload({"out": "n", "robot": "robot.json"}, root)
    (data_root / "robot.json").write_text(json.dumps({"urdf": "arm.urdf", "package_paths": ["."]}))
    assert request_from_payload({"out": "n", "robot": "robot.json"}, root).robot == str((data_root / "robot.json").resolve())


def test_form_errors_are_shown_on_the_page(client):
    r = client.post("/new", data={"out": "fresh", "size": "160by120", "actions": ["open"]})
    assert r.status_code == 400
    assert "size" in r.text and "160by120" in r.text and "WIDTHxHEIGHT" in r.text
    r = client.post("/api/runs", json={"out": "fresh", "clips": 0})
    assert r.status_code == 422 and "at least 1" in r.json()["error"]


def test_unknown_dataset_is_404(client):
    assert client.get("/api/datasets/nothing").status_code == 404
    r = client.get("/datasets/nothing")
    assert r.status_code == 404 and "no dataset &#39;nothing&#39;" in r.text


def test_resume_and_retry_requests(data_root, dataset_factory):
    from embodiswap.flows.dashboard.forms import resume_request

    root = DataRoot(data_root)
    # Made outside the dashboard: continue its clips with the settings it was made with.
    req, settings = resume_request(root, "kitchen", only_failed=True)
    assert req.source == "existing" and req.only_failed and req.out == str((data_root / "kitchen.zarr").resolve())
    assert settings["render"]["feather_px"] == 0
    # Made by the dashboard: replay its request (a killed run may not have created every clip).
    ds = dataset_factory(data_root / "made.zarr", {"c000": {"action": "cut"}})
    ds.update_attrs(request={"out": "/elsewhere/made.zarr", "source": "synthetic", "actions": ["cut"], "clips": 3})
    req, _ = resume_request(root, "made", only_failed=False)
    assert req.source == "synthetic" and req.clips == 3 and req.out == str((data_root / "made.zarr").resolve())
    # A recorded request that reads outside the root is not replayed.
    ds.update_attrs(request={"out": "x", "source": "video", "video": "/etc/hosts"})
    with pytest.raises(FormError, match="outside the data root"):
        resume_request(root, "made", only_failed=False)


def test_runs_need_prefect(client):
    r = client.post("/api/datasets/kitchen/resume")
    assert r.status_code == 409 and "Prefect" in r.json()["error"]
    r = client.post("/api/runs", json={"out": "fresh", "actions": ["open"], "frames": "8", "size": "160x120"})
    assert r.status_code == 409


def test_clip_page_shows_quality_and_the_hands_left_boxed(client, data_root):
    from embodiswap.flows.dashboard.datasets import HANDS_LEFT_TILES, hands_left_tiles
    from embodiswap.storage.dataset import Dataset

    assert 'id="quality"' not in client.get("/datasets/kitchen/clips/c000").text  # no quality step yet: no section
    quality = {"robot_actor_coverage": 0.6013, "robot_actor_area_ratio": 1.2755, "coverage_frames": 3,
               "hands_left_share": 0.5, "hands_left_frames": [1, 3], "hands_left_checked": 4,
               "hands_left_boxes": [[1, 8, 6, 16, 18], [3, 0, 0, 32, 24], [3, 2, 2, 4, 4], [9, 1, 1, 2, 2]],  # frame 9: not in the clip
               "label_rot_err_deg": None, "label_trans_err_mm": 18.1}
    Dataset.open(data_root / "kitchen.zarr").clip("c000").update_attrs(quality=quality)
    html = client.get("/datasets/kitchen/clips/c000").text
    assert 'id="quality"' in html and "60 % covered, area 1.28x" in html and "of 4 valid composite frames" in html
    assert "label rotation error" not in html  # not measured: no row
    assert "label translation error" in html and "18.1 mm" in html and "synthetic source's exact ground truth" in html
    strip = html[html.index('id="hands-left"'):]
    assert "/frames/composite/1.jpg?w=200" in strip and "/frames/composite/3.jpg?w=200" in strip and "/composite/9.jpg" not in strip
    assert strip.count('class="box"') == 3 and "left:25.0%;top:25.0%;width:25.0%;height:50.0%" in strip  # 32x24 frame
    assert "other hand taken for an object" not in html  # the segment step judged no run so
    assert "robot much larger than the arm" not in html  # no frame listed (or measured before quality v5)
    Dataset.open(data_root / "kitchen.zarr").clip("c000").update_attrs(quality={**quality, "robot_actor_oversize_frames": [2, 3]})
    assert "robot much larger than the arm</th><td class=\"num\">2 frames" in client.get("/datasets/kitchen/clips/c000").text
    api = client.get("/api/datasets/kitchen/clips/c000").json()
    assert [f["t"] for f in api["hands_left"]] == [1, 3] and api["quality"]["hands_left_share"] == 0.5
    Dataset.open(data_root / "kitchen.zarr").clip("c000").update_attrs(segment_not_wearer_frames=14)
    html = client.get("/datasets/kitchen/clips/c000").text
    assert "other hand taken for an object</th><td class=\"num\">14 frames" in html
    assert client.get("/api/datasets/kitchen/clips/c000").json()["not_wearer_frames"] == 14
    assert "arms masked by skin colour" not in html
    Dataset.open(data_root / "kitchen.zarr").clip("c000").update_attrs(segment_skin_arm_frames=9)
    assert "arms masked by skin colour</th><td class=\"num\">9 frames" in client.get("/datasets/kitchen/clips/c000").text
    assert client.get("/api/datasets/kitchen/clips/c000").json()["skin_arm_frames"] == 9
    many = hands_left_tiles({"hands_left_boxes": [[t, 0, 0, 1, 1] for t in range(30)]}, (32, 24), 30)
    assert len(many) == HANDS_LEFT_TILES and many[0]["t"] == 0 and many[-1]["t"] == 29
    assert hands_left_tiles({"hands_left_boxes": [["x"]]}, (32, 24), 4) == [] and hands_left_tiles(None, None, None) == []
