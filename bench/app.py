"""Benchmark of the app's response times (issue 10, deliverable 5), through AppTest.

Run by hand (never in CI):

    python bench/app.py            # what-if updates, the 120 km demo's scan page cold / cached
    python bench/app.py --repeat 20
    python bench/app.py --browser  # also in Chromium: streamlit run app.py, Playwright

Figures:

- **What-if update**: the What-if page already shown, one input changed (each time to a value
  not seen before, so nothing comes from the cache), the time of the rerun of the whole page
  (the surrogate, the tables, the plan view, the bar chart, the sweep of 29 values). Also the
  library calls alone (``whatif.evaluate``, ``whatif.sweep``).
- **Scan page, cold**: a fresh Python process opens the Route scan page of the shipped
  defaults (the 120 km demo route, the 164-vehicle train): imports, the model, the LTS, the
  surrogate and the page. **Cached**: the same page again in that process, in the same
  session and in a new one.

AppTest runs the script in this process without a browser (its own polling adds a few
hundred ms to each run on a busy machine); ``--browser`` measures what a user sees: the time
from a key press on the speed slider to the page showing the new result and idle, and the
Route scan page opened cold (after the What-if page, so imports and the model are loaded) and
again when cached. The machine is shared: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
APP = ROOT / "app.py"
sys.path.insert(0, str(ROOT))


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def whatif_bench(repeat: int) -> dict:
    import numpy as np
    from streamlit.testing.v1 import AppTest

    from surrogate import load_model, whatif

    at = AppTest.from_file(str(APP), default_timeout=300)
    t0 = time.perf_counter()
    at.run()
    first = time.perf_counter() - t0
    assert not at.exception, [e.value for e in at.exception]
    updates, revisits = [], []
    speeds = np.linspace(20.5, 79.5, repeat)
    for v in speeds:
        at.slider(key="wi_speed").set_value(float(round(v)))
        t0 = time.perf_counter()
        at.run()
        updates.append(time.perf_counter() - t0)
        assert not at.exception, [e.value for e in at.exception]
    for v in speeds[:5]:
        at.slider(key="wi_speed").set_value(float(round(v)))
        t0 = time.perf_counter()
        at.run()
        revisits.append(time.perf_counter() - t0)
    model = load_model()
    calls, sweeps = [], []
    for v in speeds:
        c = whatif.Condition(float(v) + 0.25, 8, 1200.0, 65.0)
        t0 = time.perf_counter()
        whatif.evaluate(model, c)
        calls.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        whatif.sweep(model, c, "speed_kmh", 10, 80, 29)
        sweeps.append(time.perf_counter() - t0)
    return {"first_render_s": first, "update_median_s": statistics.median(updates),
            "update_max_s": max(updates), "revisit_median_s": statistics.median(revisits),
            "evaluate_median_s": statistics.median(calls),
            "sweep_29_median_s": statistics.median(sweeps), "n": repeat}


def scan_page_child() -> None:
    """In a fresh process: the scan page cold, then cached (same and new session)."""
    from streamlit.testing.v1 import AppTest

    out = {}
    at = AppTest.from_file(str(APP), default_timeout=600)
    at.session_state["page"] = "Route scan"
    t0 = time.perf_counter()
    at.run()
    out["cold_s"] = time.perf_counter() - t0
    assert not at.exception, [e.value for e in at.exception]
    assert any(m.label == "Route" and m.value == "120.3 km" for m in at.metric)
    t0 = time.perf_counter()
    at.run()
    out["cached_same_session_s"] = time.perf_counter() - t0
    other = AppTest.from_file(str(APP), default_timeout=600)
    other.session_state["page"] = "Route scan"
    t0 = time.perf_counter()
    other.run()
    out["cached_new_session_s"] = time.perf_counter() - t0
    at.slider(key="scan_range").set_value((40.0, 60.0))
    t0 = time.perf_counter()
    at.run()
    out["cached_zoom_s"] = time.perf_counter() - t0
    print(json.dumps(out))


def scan_bench() -> dict:
    env = dict(os.environ)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--scan-child"], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=1200)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-3000:])
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["process_wall_s"] = wall
    return res


def browser_bench(repeat: int) -> dict:
    """Chromium through Playwright on ``streamlit run app.py`` (see tests/test_app_browser.py)."""
    import socket
    import urllib.request

    from playwright.sync_api import sync_playwright

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    exe = Path(sys.executable).parent / "streamlit"
    proc = subprocess.Popen([str(exe), "run", str(APP), "--server.headless", "true",
                             "--server.port", str(port), "--browser.gatherUsageStats", "false"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    idle = "() => !document.querySelector('[data-testid=\"stStatusWidget\"]')"
    out = {}
    try:
        for _ in range(300):
            try:
                urllib.request.urlopen(f"{url}/_stcore/health", timeout=1)
                break
            except OSError:
                time.sleep(0.2)
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium",
                                  args=["--disable-gpu", "--disable-dev-shm-usage",
                                        "--no-first-run", "--disable-background-networking"])
            page = b.new_page(viewport={"width": 1400, "height": 1000})
            t0 = time.perf_counter()
            page.goto(url)
            metric = page.get_by_test_id("stMetric").filter(has_text="Right rail")
            value = metric.get_by_test_id("stMetricValue")
            value.wait_for(timeout=300_000)
            page.wait_for_function(idle, timeout=300_000)
            out["whatif_first_s"] = time.perf_counter() - t0
            slider = page.get_by_role("slider", name="Speed [km/h]")
            times = []
            for _ in range(repeat):
                before = value.inner_text()
                slider.focus()
                t0 = time.perf_counter()
                page.keyboard.press("ArrowRight")
                page.wait_for_function(
                    "([sel, old]) => { const e = document.querySelector(sel);"
                    " return e && e.innerText !== old; }",
                    arg=["[data-testid='stMetric'] [data-testid='stMetricValue']", before],
                    timeout=60_000)
                page.wait_for_function(idle, timeout=60_000)
                times.append(time.perf_counter() - t0)
            out["whatif_update_median_s"] = statistics.median(times)
            out["whatif_update_max_s"] = max(times)
            side = page.get_by_test_id("stSidebar")
            for label, key in (("Route scan", "scan_cold_s"), ("Models and data", None),
                               ("Route scan", "scan_cached_s")):
                t0 = time.perf_counter()
                side.get_by_text(label, exact=True).click()
                if label == "Route scan":
                    page.get_by_text("Grinding plan", exact=True).first.wait_for(
                        timeout=600_000)
                page.wait_for_timeout(100)
                page.wait_for_function(idle, timeout=600_000)
                if key:
                    out[key] = time.perf_counter() - t0
            b.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=12, help="what-if updates timed")
    ap.add_argument("--browser", action="store_true", help="also measure in Chromium")
    ap.add_argument("--scan-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    os.environ.setdefault("RAILTWIN_DB", f"sqlite:///{tempfile.mkdtemp()}/bench_app.db")
    if args.scan_child:
        scan_page_child()
        return
    print(f"load average before: {loadavg()}")
    s = scan_bench()
    print(f"scan page (120 km demo, 164 vehicles), fresh process: cold {s['cold_s']:.2f} s; "
          f"cached: same session {s['cached_same_session_s']:.3f} s, new session "
          f"{s['cached_new_session_s']:.3f} s, chainage narrowed {s['cached_zoom_s']:.3f} s "
          f"(process {s['process_wall_s']:.1f} s)   load {loadavg()}")
    w = whatif_bench(args.repeat)
    print(f"what-if page: first render {w['first_render_s']:.2f} s; update after an input "
          f"change median {w['update_median_s'] * 1e3:.0f} ms, max {w['update_max_s'] * 1e3:.0f}"
          f" ms (n = {w['n']}); a value seen before {w['revisit_median_s'] * 1e3:.0f} ms; "
          f"library: evaluate {w['evaluate_median_s'] * 1e3:.1f} ms, sweep of 29 "
          f"{w['sweep_29_median_s'] * 1e3:.1f} ms   load {loadavg()}")
    if args.browser:
        b = browser_bench(args.repeat)
        print(f"browser (Chromium): what-if first render {b['whatif_first_s']:.2f} s; update "
              f"after a key press median {b['whatif_update_median_s'] * 1e3:.0f} ms, max "
              f"{b['whatif_update_max_s'] * 1e3:.0f} ms (n = {args.repeat}); Route scan page "
              f"cold {b['scan_cold_s']:.2f} s, cached {b['scan_cached_s']:.2f} s   "
              f"load {loadavg()}")


if __name__ == "__main__":
    main()
