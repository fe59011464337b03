"""The app in a real browser: ``streamlit run app.py`` headless on a free port, driven by
Playwright on the system Chromium (``/usr/bin/chromium``; ``playwright install`` downloads a
browser and is never called, ../shared/reference/components.md).

The test changes a widget (the speed slider, by the keyboard), reads the changed value and the
updated result on the page, and saves full-page screenshots under ``artifacts/``. It skips
when Chromium or Playwright is missing, unless ``RAILTWIN_REQUIRE_BROWSER=1`` (CI), where it
fails instead.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "artifacts"
CHROMIUM = os.environ.get("RAILTWIN_CHROMIUM", "/usr/bin/chromium")
REQUIRE_ENV = "RAILTWIN_REQUIRE_BROWSER"
ARGS = ["--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
        "--disable-background-networking"]


def _missing(reason: str):
    if os.environ.get(REQUIRE_ENV) == "1":
        pytest.fail(f"browser test required ({REQUIRE_ENV}=1): {reason}")
    pytest.skip(reason)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server(tmp_path):
    """``streamlit run app.py`` on a free port with a temporary store; yields its URL."""
    port = _free_port()
    streamlit = shutil.which("streamlit", path=str(Path(sys.executable).parent)) \
        or shutil.which("streamlit")
    if streamlit is None:
        _missing("the streamlit command is not installed")
    env = dict(os.environ, RAILTWIN_DB=f"sqlite:///{tmp_path / 'browser.db'}")
    log = (tmp_path / "streamlit.log").open("w")
    proc = subprocess.Popen([streamlit, "run", str(ROOT / "app.py"), "--server.headless", "true",
                             "--server.port", str(port), "--server.address", "127.0.0.1",
                             "--browser.gatherUsageStats", "false"],
                            cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(f"{url}/_stcore/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                log.flush()
                raise AssertionError("streamlit did not start: "
                                     + (tmp_path / "streamlit.log").read_text()[-2000:])
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=15)
        log.close()


def _idle(page, timeout_ms=120_000):
    """Wait until the app has finished running (no 'running' status widget), then settle."""
    page.wait_for_timeout(300)
    page.wait_for_function(
        "() => !document.querySelector('[data-testid=\"stStatusWidget\"]')", timeout=timeout_ms)
    page.wait_for_timeout(500)


def _full_page(page, path: Path):
    """Screenshot the whole page: Streamlit scrolls inside its main block, so the viewport is
    made as tall as that block first."""
    h = page.evaluate("() => { const e = document.querySelector("
                      "'[data-testid=\"stMainBlockContainer\"]');"
                      " return e.getBoundingClientRect().top + e.scrollHeight + 80; }")
    size = page.viewport_size
    page.set_viewport_size({"width": size["width"], "height": int(min(h, 8000))})
    page.wait_for_timeout(800)
    page.screenshot(path=str(path), full_page=True)
    page.set_viewport_size(size)


def test_app_in_chromium(server):
    if not Path(CHROMIUM).is_file():
        _missing(f"no Chromium at {CHROMIUM} (apt-get install -y chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed (pip install -e '.[test]')")
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(server)
            page.get_by_text("What-if: one operating condition of the locomotive").wait_for(
                timeout=120_000)
            _idle(page)
            metric = page.get_by_test_id("stMetric").filter(has_text="Right rail (low)")
            before = metric.get_by_test_id("stMetricValue").inner_text()
            slider = page.get_by_role("slider", name="Speed [km/h]")  # 50 km/h by default
            assert slider.input_value() == "50"
            slider.focus()
            for _ in range(10):
                page.keyboard.press("ArrowRight")
            assert slider.input_value() == "60"
            shown = page.get_by_test_id("stSliderThumbValue").first.inner_text()
            assert re.fullmatch(r"60( km/h)?", shown.strip()), shown
            # the rerun's result replaces the old one (wait for it: a busy machine is slow)
            page.wait_for_function(
                "([label, old]) => [...document.querySelectorAll('[data-testid=stMetric]')]"
                ".some(m => m.innerText.includes(label) && !m.innerText.includes(old))",
                arg=["Right rail (low)", before], timeout=60_000)
            _idle(page)
            after = metric.get_by_test_id("stMetricValue").inner_text()
            assert after != before, (before, after)
            _full_page(page, ARTIFACTS / "app_whatif.png")
            page.get_by_test_id("stSidebar").get_by_text("Models and data", exact=True).click()
            page.get_by_text("Retraining runs and gate decisions").wait_for(timeout=60_000)
            _idle(page)
            _full_page(page, ARTIFACTS / "app_models.png")
        finally:
            browser.close()
    assert (ARTIFACTS / "app_whatif.png").stat().st_size > 10_000
