"""The dashboard in a real browser: Playwright drives Debian's Chromium (no browser download).

Start a small synthetic dataset from the form and watch it finish; open a clip and see the Rerun
viewer's canvas inside its iframe; resume a dataset whose `embodiswap run` was killed mid-way
and see it complete. Screenshots go to the test's folder and to /tmp/dashboard-shots/.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from embodiswap.storage.dataset import Dataset
from embodiswap.tasks.dag import STEP_NAMES

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
SHOTS = Path("/tmp/dashboard-shots")
SMALL = ["--source", "synthetic", "--actions", "open", "--clips", "1", "--frames", "8", "--size", "160x120"]

pytestmark = [pytest.mark.slow, pytest.mark.timeout(420)]


@pytest.fixture()
def browser(tmp_path):
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (`apt-get install -y chromium`, as .ci/run does)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(str(tmp_path / "chromium-profile"), executable_path=str(CHROMIUM),
                                                   headless=True, args=ARGS, viewport={"width": 1400, "height": 1000})
        yield ctx
        ctx.close()


def _shot(page, tmp_path: Path, name: str, full_page: bool = True) -> None:
    """Save a picture of the page for people to look at (no check rests on it): a page kept busy
    by the software-WebGL viewer on a loaded machine may not give one in time, and is skipped
    (a screenshot timed out at 30 s in the test suite on 2026-12-24)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    path = tmp_path / "shots" / f"{name}.png"
    path.parent.mkdir(exist_ok=True)
    try:
        page.screenshot(path=str(path), full_page=full_page, timeout=90_000)
    except PlaywrightTimeout:
        print(f"screenshot {name}: the page gave none in 90 s (busy); skipped")
        return
    SHOTS.mkdir(exist_ok=True)
    shutil.copy(path, SHOTS / path.name)


def _wait_run_end(page, d, timeout_s: float) -> str:
    """Wait for the page's run state to be final (the page polls the API and reloads itself)."""
    deadline = time.time() + timeout_s
    state = ""
    while time.time() < deadline:
        try:
            state = page.locator("#run-state").inner_text(timeout=5000)
        except Exception:  # the page reloads itself when the run ends
            state = ""
        if state in ("Completed", "Failed", "Crashed", "Cancelled"):
            return state
        time.sleep(1)
    flows_log = (d.data_root / ".dashboard" / "logs" / "flows.log")
    raise AssertionError(f"run state {state!r} after {timeout_s} s; flow server log:\n"
                         f"{flows_log.read_text()[-4000:] if flows_log.exists() else '(none)'}")


def _wait_drawn(page, selector: str, timeout_s: float) -> bool:
    """Wait until the element's pixels show a picture: a canvas not yet drawn is one flat colour."""
    import cv2
    import numpy as np

    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    deadline = time.time() + timeout_s
    while time.time() < deadline:
        left_ms = max(1000.0, 1000.0 * (deadline - time.time()))
        try:  # a software-WebGL viewer can keep the page busy for a while on a loaded machine: wait, do not fail
            box = page.locator(selector).bounding_box(timeout=left_ms)
            png = page.screenshot(clip=box, timeout=left_ms)  # viewport coordinates, like the box
        except PlaywrightTimeout:
            continue
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
        if float(img.std()) > 20:
            return True
        time.sleep(1)
    return False


class KilledRun:
    """`embodiswap run` of a small dataset, SIGKILLed once some of its steps are done but not all."""

    def __init__(self, root: Path, env: dict, tmp_path: Path) -> None:
        self.out = root / "killed.zarr"
        self.log_path = tmp_path / "killed-run.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen([str(Path(sys.executable).parent / "embodiswap"), "run", "--out", str(self.out), *SMALL],
                                     env=env, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)

    def kill_midway(self, timeout_s: float = 180) -> int:
        """Wait until two steps are done, SIGKILL the run's process group; returns the steps done."""
        deadline = time.time() + timeout_s
        try:
            while time.time() < deadline:
                if self.proc.poll() is not None:
                    raise AssertionError(f"the run ended before it could be killed:\n{self.log_path.read_text()}")
                try:
                    done = [s for c in Dataset.open(self.out, mode="r").clips() for s, m in c.steps().items() if m.status == "done"]
                except Exception:  # not created yet
                    done = []
                if len(done) >= 2:
                    return len(done)
                time.sleep(0.2)
            raise AssertionError(f"the run did not get two steps done in {timeout_s} s:\n{self.log_path.read_text()}")
        finally:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            self._log.close()


def _new_page(browser, errors: list[str]):
    page = browser.new_page()
    page.on("pageerror", lambda e: errors.append(str(e)))
    return page


def test_dashboard_in_a_browser(tmp_path, prefect_server, start_dashboard, browser):
    t0 = time.time()
    phase = lambda what: print(f"[{time.time() - t0:6.1f} s] {what}", flush=True)  # noqa: E731
    root = tmp_path / "dash"
    root.mkdir()
    env = dict(os.environ)  # PREFECT_API_URL: the session's server, which the dashboard connects to
    killed = KilledRun(root, env, tmp_path)  # a run from a terminal, killed mid-way while the dashboard starts
    d = start_dashboard(root, env, tmp_path / "dashboard.log")
    d.data_root = root
    assert killed.kill_midway() < 12
    phase('killed run killed')
    d.wait_ready()
    phase('dashboard ready')
    errors: list[str] = []
    page = _new_page(browser, errors)

    # 1. The datasets page shows the killed dataset as partial.
    page.goto(d.url + "/")
    row = page.locator("#datasets tr[data-dataset=killed]")
    assert "1 partial" in row.inner_text()
    _shot(page, tmp_path, "1-datasets")

    # 2. Start a dataset from the generated form; a bad size is refused with pydantic's message.
    page.click("text=Start a dataset")
    page.fill("#f-out", "first")
    for action in ("close", "pour", "cut", "place"):
        page.uncheck(f"input[name=actions][value={action}]")
    page.fill("#f-clips", "1")
    page.fill("#f-frames", "8")
    page.fill("#f-size", "160by120")
    page.click("#start")
    assert "WIDTHxHEIGHT" in page.locator("#form-error").inner_text()
    assert page.input_value("#f-out") == "first"  # the form keeps what was typed
    _shot(page, tmp_path, "2-form-error")
    page.fill("#f-size", "160x120")
    page.click("#start")
    page.wait_for_url(f"{d.url}/datasets/first?run=*")
    assert page.get_attribute("#run-link", "href").startswith(f"{prefect_server.removesuffix('/api')}/runs/flow-run/")

    # 3. Meanwhile, resume the killed dataset from its page.
    phase("first started")
    other = _new_page(browser, errors)
    other.goto(d.url + "/datasets/killed")
    assert "1 partial" in other.locator("#states").inner_text()
    _shot(other, tmp_path, "3-killed-partial")
    other.click("#resume")

    # 4. Both finish; the pages follow them live and show the clips done.
    assert _wait_run_end(page, d, 240) == "Completed", d.log()
    assert "1 done" in page.locator("#states").inner_text()
    _shot(page, tmp_path, "4-dataset-done")
    phase("first done")
    assert _wait_run_end(other, d, 240) == "Completed", d.log()
    states = other.locator("#states").inner_text()
    assert "1 done" in states and "0 partial" in states, states
    _shot(other, tmp_path, "5-killed-resumed")
    phase("killed resumed")
    other.close()

    # 5. A clip: thumbnails, the step table, and the Rerun viewer's canvas inside the iframe.
    rrd_fetched: list[str] = []
    # The viewer fetches the recording from its worker: seen by the context, not by the page.
    browser.on("response", lambda r: rrd_fetched.append(r.url) if r.url.endswith(".rrd") and r.status == 200 else None)
    clip_id = page.locator("#clips tbody a").first.inner_text()
    page.locator("#clips tbody a").first.click()
    page.wait_for_url(f"{d.url}/datasets/first/clips/{clip_id}")
    thumbs = page.locator("#thumbs img").all()
    assert len(thumbs) == 16  # 8 frames, source and composite
    for img in thumbs:  # each one a decoded JPEG from the app (decode() rejects a broken image)
        assert img.evaluate("i => i.decode().then(() => i.naturalWidth)") == 160, img.get_attribute("src")
    assert page.locator("#steps tbody tr").count() == len(STEP_NAMES)  # one row per pipeline step
    page.frame_locator("#viewer").locator("canvas").first.wait_for(timeout=90_000)
    phase("viewer canvas")
    _shot(page, tmp_path, "6-clip")
    # Chromium does not animate a cross-origin iframe out of view, and the viewer loads the
    # recording from its animation loop: bring it into view, then it fetches the clip's .rrd
    # from the app and draws it.
    page.locator("#viewer").scroll_into_view_if_needed()
    deadline = time.time() + 90
    while not rrd_fetched and time.time() < deadline:
        page.wait_for_timeout(500)
    assert any(r.endswith(f"/files/first/{clip_id}.rrd") for r in rrd_fetched), rrd_fetched
    # software WebGL beside a busy machine: the viewer drew nothing in 90 s on a run beside a
    # pipeline run and beside the test suite (2026-12-24), and drew at once on an idle machine
    assert _wait_drawn(page, "#viewer", 240), "the Rerun viewer drew nothing in 240 s"
    _shot(page, tmp_path, "7-clip-viewer", full_page=False)
    phase("viewer drawn")

    # 6. The Policy page (no model folder yet) and its training form, which offers the datasets.
    page.goto(d.url + "/policy")
    assert page.locator("#no-models").count() == 1
    _shot(page, tmp_path, "8-policy")
    page.click("#train-link")
    assert page.locator("#f-data option[value=first]").count() == 1
    _shot(page, tmp_path, "9-policy-train-form")
    assert not errors, errors

    page.close()
    below = d.descendants()
    assert d.interrupt() == 0, d.log()
    assert not d.left_behind(below), d.left_behind(below)
    phase("stopped")
