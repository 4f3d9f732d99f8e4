"""The boundary editor driven by the keyboard in a real browser (Debian's Chromium via Playwright)."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from embodiswap.flows.dashboard.app import DashboardConfig, create_app
from embodiswap.storage import boundaries as B
from embodiswap.storage.dataset import ClipAttrs, Dataset

CHROMIUM = Path("/usr/bin/chromium")
T = 30


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def served(tmp_path):
    import uvicorn

    root = tmp_path / "root"
    root.mkdir()
    ds = Dataset.create(root / "kit.zarr")
    K = [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]]
    clip = ds.create_clip("c0", ClipAttrs(source="test", action="open", hand="right", fps=30.0, K=K, size=(64, 48), num_frames=T))
    rgb = np.zeros((T, 48, 64, 3), np.uint8)
    rgb[..., 0] = (np.arange(T) * 8)[:, None, None]
    clip.write_array("source/rgb", rgb)
    port = _free_port()
    app = create_app(DashboardConfig(data_root=root, prefect_ui_url=None, viewer_port=None, prefect=False))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    deadline = time.time() + 30
    while not server.started and time.time() < deadline:
        time.sleep(0.1)
    yield f"http://127.0.0.1:{port}", root / "kit.zarr"
    server.should_exit = True
    th.join(timeout=10)


def test_keyboard_sets_start_end_and_hand_and_saves(served, tmp_path):
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    url, ds = served
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page()
        page.goto(f"{url}/datasets/kit/clips/c0")
        page.wait_for_selector("#b-state:has-text('not set')")
        page.focus("#boundary")
        for _ in range(3):
            page.keyboard.press("ArrowRight")
        page.keyboard.press("s")
        page.keyboard.press("Shift+ArrowRight")  # +10
        page.keyboard.press("ArrowRight")
        page.keyboard.press("]")
        page.keyboard.press("l")
        assert page.inner_text("#b-state").startswith("not saved")
        assert (page.inner_text("#b-start"), page.inner_text("#b-end"), page.inner_text("#b-hand")) == ("3", "14", "left")
        assert page.input_value("#frame") == "14"  # the big frames follow the editor's frame
        page.keyboard.press("Enter")
        page.wait_for_function("document.querySelector('#b-state').textContent === 'saved'")
        page.screenshot(path=str(tmp_path / "boundary-editor.png"), full_page=True)
        browser.close()
    saved = B.load(ds).clips["c0"]
    assert (saved.start, saved.end, saved.hand, saved.origin) == (3, 14, "left", "manual")
