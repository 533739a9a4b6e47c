"""Helpers of the browser tests: Debian's chromium, headless, driven by Selenium through the
system's chromedriver (no Selenium Manager, no download), and the page's own hooks."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

CHROMIUM = os.environ.get("RIVETPLAN_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("RIVETPLAN_CHROMEDRIVER", "/usr/bin/chromedriver")
ARTEFACTS = Path(__file__).resolve().parents[2] / "test-artefacts" / "browser"


def have_browser() -> bool:
    return Path(CHROMIUM).is_file() and Path(CHROMEDRIVER).is_file()


def start_browser(download_dir: Path, width: int = 1400, height: int = 1000):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu",
                "--no-first-run", "--disable-extensions", "--disable-background-networking",
                "--enable-unsafe-swiftshader", f"--window-size={width},{height}"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    opts.add_experimental_option("prefs", {
        "download.default_directory": str(download_dir),
        "download.prompt_for_download": False,
        "safebrowsing.enabled": False,
    })
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(60)
    # headless chromium: allow downloads into download_dir
    driver.execute_cdp_cmd("Page.setDownloadBehavior",
                           {"behavior": "allow", "downloadPath": str(download_dir)})
    return driver


def console_errors(driver) -> list[dict]:
    """The browser console's entries of level SEVERE since the last call."""
    return [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]


def wait_for(driver, script: str, timeout: float = 60.0, poll: float = 0.1):
    """Poll `return <script>` until it is truthy; its value, or TimeoutError."""
    end = time.monotonic() + timeout
    value = None
    while time.monotonic() < end:
        value = driver.execute_script(f"return {script};")
        if value:
            return value
        time.sleep(poll)
    raise TimeoutError(f"waited {timeout} s for {script!r}, last value {value!r}")


def wait_for_file(folder: Path, timeout: float = 30.0) -> Path:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        done = [p for p in folder.iterdir() if not p.name.endswith(".crdownload")]
        busy = [p for p in folder.iterdir() if p.name.endswith(".crdownload")]
        if done and not busy:
            return done[0]
        time.sleep(0.1)
    raise TimeoutError(f"no download in {folder} after {timeout} s")


def traces(driver, element_id: str) -> list[dict]:
    """The plotly traces drawn in element `element_id` (name, meta, point counts)."""
    return json.loads(driver.execute_script(
        "const gd = document.getElementById(arguments[0]);"
        "return JSON.stringify((gd.data || []).map(t => ({name: t.name, meta: t.meta || null,"
        " n: (t.x || []).length, x: t.x, y: t.y, z: t.z || null,"
        " customdata: t.customdata || null})));",
        element_id))


def screenshot(driver, element_id: str, name: str) -> Path:
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTEFACTS / f"{name}.png"
    el = driver.find_element("id", element_id)
    driver.execute_script("arguments[0].scrollIntoView({block: 'start'});", el)
    el.screenshot(str(path))
    return path


def clean(folder: Path) -> None:
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
