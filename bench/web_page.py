"""The web page's times, measured in the browser (headless Debian chromium, Selenium).

Starts `rivetplan serve` on a free loopback port with a fresh data directory, loads the page
(`--loads` times, a new browser each: no cache), then plans the flat example (243 holes) from
the page and prints, from the page's own performance.now() marks:
- page load: navigation start to DOMContentLoaded and load, and to "ready" (the service's
  facts, the examples and the first map slice drawn);
- the plan: click on Plan to the first draw (the panel), and to every view drawn.
Screenshots of the views go to --shots (default test-artefacts/bench-web/); --readme also
writes docs/web-page.png (the whole page).

    python bench/web_page.py [--loads 3] [--example flat_panel] [--timing ocp] [--readme]
    python bench/web_page.py --loads 1 --grid 1000    # bench/plan.py's 1000-hole grid, uploaded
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

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.app import browser  # noqa: E402
from tests.app.live import free_port  # noqa: E402

VIEWS = ("summary-box", "panel-plot", "timeline-plot", "plot-q", "plot-tau_rigid",
         "plot-tau_total", "plot-deflection", "plot-tip", "arm-plot", "map-plot")


def serve(data_dir: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = {**os.environ, "RIVETPLAN_DATA_DIR": data_dir, "RIVETPLAN_LOG_LEVEL": "warning"}
    for k in ("RIVETPLAN_DATABASE_URL", "RIVETPLAN_API_KEY", "RIVETPLAN_MAP_FILE"):
        env.pop(k, None)
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port)],
                            env=env)
    url = f"http://127.0.0.1:{port}"
    end = time.monotonic() + 120
    while time.monotonic() < end:
        try:
            if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                return proc, url
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    proc.terminate()
    raise SystemExit("the server did not become ready")


def load(driver, url: str) -> dict:
    driver.get(url + "/")
    browser.wait_for(driver, "document.body.dataset.ready", 60)
    return driver.execute_script(
        "const n = performance.getEntriesByType('navigation')[0];"
        "return {dom: n.domContentLoadedEventEnd, load: n.loadEventEnd,"
        " ready: window.rivetplan.timings.ready};")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loads", type=int, default=3)
    ap.add_argument("--example", default="flat_panel")
    ap.add_argument("--shots", type=Path, default=ROOT / "test-artefacts" / "bench-web")
    ap.add_argument("--timing", default=None, help="the timing backend (default: the page's)")
    ap.add_argument("--grid", type=int, default=0,
                    help="upload bench/plan.py's N-hole grid instead of picking the example")
    ap.add_argument("--readme", action="store_true", help="also write docs/web-page.png")
    args = ap.parse_args()
    args.shots.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        proc, url = serve(tmp)
        try:
            loads = []
            for _ in range(args.loads):
                d = browser.start_browser(Path(tmp))
                loads.append(load(d, url))
                d.quit()
            for key in ("dom", "load", "ready"):
                v = [x[key] for x in loads]
                print(f"page load, {key:5s}: median {statistics.median(v):6.0f} ms "
                      f"(runs: {', '.join(f'{x:.0f}' for x in v)})")
            d = browser.start_browser(Path(tmp), height=1100)
            load(d, url)
            from selenium.webdriver.support.ui import Select

            if args.grid:
                sys.path.insert(0, str(ROOT / "bench"))
                from plan import grid_pattern

                path = Path(tmp) / f"grid_{args.grid}.json"
                path.write_text(json.dumps(grid_pattern(args.grid)))
                args.example = path.stem
                d.find_element("id", "pattern-file").send_keys(str(path))
            else:
                Select(d.find_element("id", "example")).select_by_value(args.example)
            browser.wait_for(d, "!document.getElementById('plan-button').disabled", 60)
            info = d.find_element("id", "pattern-info").text
            if args.timing:
                Select(d.find_element("id", "timing")).select_by_value(args.timing)
            info += f"; timing {d.find_element('id', 'timing').get_attribute('value')}"
            d.find_element("id", "plan-button").click()
            browser.wait_for(d, "document.body.dataset.viewsDrawn || "
                                "document.getElementById('plan-error').textContent", 300)
            failed = d.find_element("id", "plan-error").text
            if failed:
                d.quit()
                raise SystemExit(f"the plan failed, the page says: {failed}")
            t = d.execute_script("return window.rivetplan.timings")
            plan = d.execute_script("return window.rivetplan.plan.summary")
            print(f"{info}; planned {plan['n_planned']}, cycle {plan['cycle_time_s']:.1f} s, "
                  f"solved in {plan['solve_time_s']:.2f} s (server)")
            print(f"click on Plan -> first draw (the panel): {t['firstDraw'] - t['planStart']:.0f}"
                  f" ms; -> every view drawn: {t['allDrawn'] - t['planStart']:.0f} ms")
            print("  after the first draw, in parallel: arm drawn "
                  f"{t['armDrawn'] - t['firstDraw']:.0f} ms, map slice "
                  f"{t['mapDrawn'] - t['firstDraw']:.0f} ms; series fetched "
                  f"{t['seriesFetched'] - t['firstDraw']:.0f} ms, channels drawn "
                  f"{t['channelsDrawn'] - t['firstDraw']:.0f} ms")
            errors = browser.console_errors(d)
            print(f"console errors: {len(errors)}")
            for view in VIEWS:
                el = d.find_element("id", view)
                d.execute_script("arguments[0].scrollIntoView({block: 'start'});", el)
                el.screenshot(str(args.shots / f"{args.example}-{view}.png"))
            print(f"screenshots: {args.shots}/{args.example}-*.png")
            if args.readme:
                height = d.execute_script("return document.body.scrollHeight")
                d.set_window_size(1400, height + 100)
                d.execute_script("window.scrollTo(0, 0)")
                time.sleep(1.0)
                out = ROOT / "docs" / "web-page.png"
                out.parent.mkdir(exist_ok=True)
                d.save_screenshot(str(out))
                print(f"page screenshot: {out}")
            d.quit()
        finally:
            proc.terminate()
            proc.wait(timeout=30)


if __name__ == "__main__":
    main()
