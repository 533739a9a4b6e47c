"""The page in a real browser: `rivetplan serve` on a loopback port, Debian's chromium
(headless) through Selenium and the system's chromedriver.

One server and one browser for the module, the tests in order: load the page, plan the
curved example (a background plan: 202, then progress), count what the panel draws against
the plan, hover a hole, move the arm's time slider, click a hole, download a trajectory,
upload bad patterns. What a test needs from the ones before it (the page loaded, the curved
example planned) is a module fixture: pytest-xdist's work stealing may hand any later part of
the module to another worker, whose own server and browser then get it from the fixture.
Screenshots of the views go to test-artefacts/browser/. Every test fails on any error in the
browser console.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.app import browser
from tests.app.test_server import Server

# skipped on a machine without the browser, but never in CI (.ci/run installs it)
pytestmark = pytest.mark.skipif(not browser.have_browser() and not os.environ.get("CI"),
                                reason="needs /usr/bin/chromium and /usr/bin/chromedriver "
                                       "(apt-get install chromium chromium-driver)")

SHIPPED_MAP = Path(__file__).resolve().parents[2] / "dynamics" / "data" / "default_map.npz"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("data"), SHIPPED_MAP)
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def downloads(tmp_path_factory):
    return tmp_path_factory.mktemp("downloads")


@pytest.fixture(scope="module")
def driver(server, downloads):
    d = browser.start_browser(downloads)
    yield d
    d.quit()


@pytest.fixture(autouse=True)
def no_console_errors(driver, request):
    """Any error in the console fails the test; a test marked expected_http_errors(...)
    allows the browser's own network entries for those statuses (the answers it provokes)."""
    browser.console_errors(driver)  # what came before this test is the earlier test's
    yield
    mark = request.node.get_closest_marker("expected_http_errors")
    allowed = tuple(f"status of {s} " for s in (mark.args if mark else ()))
    errors = [e for e in browser.console_errors(driver)
              if not (e.get("source") == "network" and any(a in e["message"] for a in allowed))]
    assert not errors, f"errors in the browser console: {errors}"


@pytest.fixture(scope="module")
def api(server):
    with httpx.Client(base_url=server.url, timeout=60) as c:
        yield c


def select(driver, element_id: str, value: str) -> None:
    from selenium.webdriver.support.ui import Select

    Select(driver.find_element("id", element_id)).select_by_value(value)


@pytest.fixture(scope="module")
def page(driver, server) -> float:
    """The page loaded and ready -> the wall time it took [s]."""
    t0 = time.monotonic()
    driver.get(server.url + "/")
    browser.wait_for(driver, "document.body.dataset.ready", 30)
    return time.monotonic() - t0


@pytest.fixture(scope="module")
def curved_plan(driver, page) -> dict:
    """The curved example planned from the page and drawn: {id, info (the pattern's line
    before planning), seen (the progress the page saw)}."""
    select(driver, "example", "curved_panel")
    browser.wait_for(driver, "!document.getElementById('plan-button').disabled", 30)
    info = driver.find_element("id", "pattern-info").text
    select(driver, "timing", "ruckig")  # the quickest backend: this tests the page, not the OCP
    driver.find_element("id", "plan-button").click()
    plan_id = browser.wait_for(driver, "document.body.dataset.viewsDrawn", 120)
    return {"id": plan_id, "info": info,
            "seen": driver.execute_script("return window.rivetplan.progressSeen")}


def test_page_loads(driver, page):
    wall = page
    nav = driver.execute_script(
        "const n = performance.getEntriesByType('navigation')[0];"
        "return [n.domContentLoadedEventEnd, n.loadEventEnd, window.rivetplan.timings.ready];")
    print(f"page load: DOMContentLoaded {nav[0]:.0f} ms, load {nav[1]:.0f} ms, ready (service, "
          f"robot, examples, map slice drawn) {nav[2]:.0f} ms; wall {wall:.2f} s")
    assert driver.title == "rivetplan"
    assert not driver.find_element("id", "api-key").is_displayed()  # no key on this server
    assert driver.execute_script("return typeof Plotly") == "object"
    options = [o.get_attribute("value") for o in
               driver.find_element("id", "example").find_elements("tag name", "option")]
    assert {"curved_panel", "flat_panel"} <= set(options)
    assert browser.traces(driver, "map-plot")[0]["n"] == 36  # the shipped 10-degree map's theta2


def test_plan_the_curved_example(driver, api, curved_plan):
    assert "271 holes" in curved_plan["info"]
    plan_id, seen = curved_plan["id"], curved_plan["seen"]
    assert seen[0][0] == "running" and seen[-1] == ["done", 1.0]  # a 202, then progress
    values = [p for _, p in seen]
    assert values == sorted(values)
    assert driver.find_element("id", "progress").get_attribute("value") == "1"
    assert "done 100 %" in driver.find_element("id", "progress-label").text
    for view in ("summary-box", "panel-plot", "timeline-plot", "plot-q", "plot-tau_total",
                 "plot-tip", "arm-plot", "map-plot"):
        browser.screenshot(driver, view, f"curved-{view}")
    plan = api.get(f"/v1/plans/{plan_id}").json()
    assert plan["status"] == "done" and plan["request"]["options"]["timing"] == "ruckig"
    # as many markers as the plan has holes, per class
    want = Counter(h["class"] for h in plan["holes"]) + Counter(r["class"]
                                                                for r in plan["rejected"])
    drawn = Counter()
    for t in browser.traces(driver, "panel-plot"):
        if t["meta"] and t["meta"]["kind"] == "holes":
            drawn[t["meta"]["cls"]] += t["n"]
    assert drawn == want and sum(drawn.values()) == plan["summary"]["n_holes"] == 271
    # the order as a path of n - 1 segments, from the start marker
    order = [t for t in browser.traces(driver, "panel-plot") if t["name"] == "order"][0]
    assert order["n"] - 1 == len(plan["order"]) - 1 == plan["summary"]["n_planned"] - 1
    start = [t for t in browser.traces(driver, "panel-plot") if t["name"].startswith("start")][0]
    assert (start["x"][0], start["y"][0]) == (order["x"][0], order["y"][0])
    # the timeline: one bar per hole for each of move, settle, rivet
    bars = {t["name"]: t["n"] for t in browser.traces(driver, "timeline-plot")}
    assert bars == {"move": len(plan["order"]), "settle": len(plan["order"]),
                    "rivet": len(plan["order"])}
    # the channels hold the plan's whole time, bounded
    q = browser.traces(driver, "plot-q")
    assert len(q) == 3 and 0 < q[0]["n"] <= 2000
    assert q[0]["x"][-1] == pytest.approx(plan["holes"][-1]["departure_s"], abs=30)
    shots = driver.execute_script("return window.rivetplan.timings")
    print("curved example, ms after the click: " + ", ".join(
        f"{k} {v - shots['planStart']:.0f}" for k, v in shots.items() if v >= shots["planStart"]))


def marker_pixel(driver, element_id: str, trace: int, point: int) -> tuple[float, float]:
    """Offsets of a scatter point from the plot element's centre [CSS px]."""
    return tuple(driver.execute_script(
        "const gd = document.getElementById(arguments[0]); const L = gd._fullLayout;"
        "const t = gd.data[arguments[1]]; const r = gd.getBoundingClientRect();"
        "const x = L.xaxis.l2p(t.x[arguments[2]]) + L.xaxis._offset;"
        "const y = L.yaxis.l2p(t.y[arguments[2]]) + L.yaxis._offset;"
        "return [x - r.width / 2, y - r.height / 2];", element_id, trace, point))


def first_hole_trace(driver) -> tuple[int, dict]:
    for i, t in enumerate(browser.traces(driver, "panel-plot")):
        if t["meta"] and t["meta"]["kind"] == "holes" and not t["meta"]["rejected"]:
            return i, t
    raise AssertionError("no planned holes drawn")


def test_hover_shows_the_hole(curved_plan, driver):
    from selenium.webdriver.common.action_chains import ActionChains

    i, t = first_hole_trace(driver)
    gd = driver.find_element("id", "panel-plot")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", gd)
    # the hole whose marker is farthest from every other hole's (in pixels): on the dense
    # curved panel a hover near a neighbour once named the neighbour under load
    holes = [j for j, tr in enumerate(browser.traces(driver, "panel-plot"))
             if tr["meta"] and tr["meta"]["kind"] == "holes"]
    pix = {j: np.array(driver.execute_script(
        "const gd = document.getElementById(arguments[0]); const L = gd._fullLayout;"
        "const t = gd.data[arguments[1]];"
        "return t.x.map((x, m) => [L.xaxis.l2p(x), L.yaxis.l2p(t.y[m])]);", "panel-plot", j))
        for j in holes}
    gap = np.linalg.norm(pix[i][:, None] - np.vstack([pix[j] for j in holes])[None], axis=-1)
    at = sum(len(pix[j]) for j in holes[: holes.index(i)])  # trace i's first point
    gap[np.arange(len(pix[i])), at + np.arange(len(pix[i]))] = np.inf  # the marker itself
    k = int(np.argmax(gap.min(axis=1)))
    dx, dy = marker_pixel(driver, "panel-plot", i, k)
    ActionChains(driver).move_to_element_with_offset(gd, int(dx), int(dy)).perform()
    text = browser.wait_for(driver, "(document.querySelector('#panel-plot .hoverlayer .hovertext')"
                                    " || {}).textContent", 10)
    assert t["customdata"][k] in text and "branch" in text and "peak tip deflection" in text
    assert "natural frequencies" in text and "residual on arrival" in text
    browser.screenshot(driver, "panel-plot", "curved-hover")


def test_time_slider_moves_the_arm(curved_plan, driver, api):
    from selenium.webdriver.common.keys import Keys

    def arm():
        return [t for t in browser.traces(driver, "arm-plot") if t["name"] == "arm"][0]

    before = arm()
    slider = driver.find_element("id", "arm-slider")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", slider)
    slider.click()  # to the middle
    slider.send_keys(Keys.END)
    after = arm()
    assert after["x"] != before["x"] or after["z"] != before["z"]
    plan_id = driver.execute_script("return window.rivetplan.plan.id")
    frames = api.get(f"/v1/plans/{plan_id}/arm", params={"frames": 600}).json()
    tool = [after["x"][-1], after["y"][-1], after["z"][-1]]
    assert tool == pytest.approx(frames["points_m"][-1][3])
    assert f"{frames['duration_s']:.1f} s" in driver.find_element("id", "arm-time").text
    browser.screenshot(driver, "arm-plot", "curved-arm-end")


def test_clicking_a_hole_jumps_the_plots_to_its_dwell(curved_plan, driver):
    from selenium.webdriver.common.action_chains import ActionChains

    i, t = first_hole_trace(driver)
    k = t["n"] // 3
    hole_id = t["customdata"][k]
    gd = driver.find_element("id", "panel-plot")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", gd)
    dx, dy = marker_pixel(driver, "panel-plot", i, k)
    ActionChains(driver).move_to_element_with_offset(gd, int(dx), int(dy)).click().perform()
    zoom = browser.wait_for(driver, "document.body.dataset.zoom", 20)
    a, b = (float(v) for v in zoom.split(","))
    hole = driver.execute_script(
        "return window.rivetplan.plan.holes.find(h => h.id === arguments[0])", hole_id)
    assert a < hole["arrival_s"] < hole["departure_s"] < b
    assert b - a < 3 * (hole["departure_s"] - hole["arrival_s"]) + 0.2
    q = browser.traces(driver, "plot-q")[0]
    assert q["x"][0] >= a - 1e-6 and q["x"][-1] <= b + 1e-6
    browser.screenshot(driver, "plot-tau_total", "curved-dwell-torque")


def test_download_returns_the_file(curved_plan, driver, downloads):
    select(driver, "dl-format", "csv")
    rate = driver.find_element("id", "dl-rate")
    rate.clear()
    rate.send_keys("50")
    link = driver.find_element("id", "download")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", link)
    link.click()
    path = browser.wait_for_file(downloads)
    lines = path.read_text().splitlines()
    duration = driver.execute_script("return window.rivetplan.arm.duration_s")
    assert path.name.endswith("-50hz.csv")
    assert lines[0].startswith("t,q1,q2,q3,qd1") and ",phase,hole," in lines[0]
    assert len(lines) - 1 == pytest.approx(duration * 50 + 1, abs=2)


def upload(driver, path: Path) -> str:
    field = driver.find_element("id", "pattern-file")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", field)
    driver.execute_script("document.getElementById('pattern-error').textContent = '';")
    field.send_keys(str(path))
    return browser.wait_for(driver, "document.getElementById('pattern-error').textContent", 20)


@pytest.mark.expected_http_errors(422)
def test_a_bad_pattern_shows_its_error_next_to_the_field(page, driver, tmp_path):
    bad = json.loads((Path(__file__).resolve().parents[2] / "examples" /
                      "flat_panel.json").read_text())
    bad["holes"][3]["normal"] = [0.0, 0.0, 2.0]  # not a unit vector
    path = tmp_path / "bad_panel.json"
    path.write_text(json.dumps(bad))
    message = upload(driver, path)
    assert bad["holes"][3]["id"] in message and "normal" in message
    # next to the field: the message sits in the pattern's section, under the file input
    same = driver.execute_script(
        "return document.getElementById('pattern-error').closest('section') === "
        "document.getElementById('pattern-file').closest('section')")
    assert same
    assert "invalid" in driver.find_element("id", "drop-zone").get_attribute("class")
    assert driver.find_element("id", "plan-button").get_attribute("disabled")
    browser.screenshot(driver, "inputs", "bad-pattern-json")
    csv = tmp_path / "bad.csv"
    csv.write_text("id,x,y,z\na,100,0,0\nb,110,oops,0\n")
    message = upload(driver, csv)
    assert message == "line 3: y must be a number, got 'oops'"
    text = tmp_path / "broken.json"
    text.write_text('{"holes": [')
    assert "is not JSON" in upload(driver, text)
    browser.screenshot(driver, "inputs", "bad-pattern-not-json")


@pytest.mark.expected_http_errors(422)
def test_a_bad_gun_shows_its_error_next_to_the_gun_field(page, driver):
    select(driver, "example", "flat_panel")
    browser.wait_for(driver, "!document.getElementById('plan-button').disabled", 30)
    blows = driver.find_element("id", "gun-blows")
    blows.clear()
    blows.send_keys("2.5")
    driver.find_element("id", "plan-button").click()
    message = browser.wait_for(
        driver, "document.querySelector('[data-for=\"gun.blows\"]').textContent", 20)
    assert "gun.blows" in message
    assert "invalid" in blows.get_attribute("class")


def test_a_stored_plan_reopens(curved_plan, driver, api):
    from selenium.common.exceptions import StaleElementReferenceException

    curved = driver.execute_script("return window.rivetplan.plan.id")
    select(driver, "example", "flat_panel")  # another pattern; the curved plan stays stored
    driver.find_element("id", "history-refresh").click()
    css = f'#history li[data-id="{curved}"]'
    browser.wait_for(driver, f"document.querySelector('{css}')", 10)
    listed = [p["id"] for p in api.get("/v1/plans").json()["plans"]]
    items = driver.execute_script(
        "return [...document.querySelectorAll('#history li')].map(li => li.dataset.id)")
    assert items == listed  # newest first, as GET /v1/plans
    driver.execute_script("document.body.dataset.viewsDrawn = '';")
    for _ in range(5):  # the list may be redrawn (a refresh still in flight) under the click
        try:
            item = driver.find_element("css selector", css)
            driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", item)
            item.click()
            break
        except StaleElementReferenceException:
            time.sleep(0.2)
    assert browser.wait_for(driver, "document.body.dataset.viewsDrawn", 60) == curved
    assert "current" in driver.find_element("css selector", css).get_attribute("class")


@pytest.mark.expected_http_errors(401, 413)
def test_with_an_api_key_the_page_asks_for_it_and_sends_it(driver, tmp_path):
    srv = Server(tmp_path / "data", SHIPPED_MAP)
    srv.env.update({"RIVETPLAN_API_KEY": "s3cret", "RIVETPLAN_WARM_POOL": "false",
                    "RIVETPLAN_MAX_HOLES": "250"})
    srv.start()
    try:
        driver.get(srv.url + "/")
        browser.wait_for(driver, "document.body.dataset.ready", 30)
        key = driver.find_element("id", "api-key")
        assert key.is_displayed()
        select(driver, "example", "flat_panel")  # POST /v1/suitability without the key: 401
        message = browser.wait_for(
            driver, "document.querySelector('[data-for=\"api-key\"]').textContent", 20)
        assert "Authorization" in message
        assert driver.find_element("id", "plan-button").get_attribute("disabled")
        key.send_keys("s3cret")
        select(driver, "example", "")
        select(driver, "example", "flat_panel")
        browser.wait_for(driver, "!document.getElementById('plan-button').disabled", 30)
        assert "243 holes" in driver.find_element("id", "pattern-info").text
        select(driver, "example", "curved_panel")  # 271 holes, over this server's 250: 413
        message = browser.wait_for(driver, "document.getElementById('pattern-error').textContent",
                                   20)
        assert message.startswith("too large:") and "271" in message
    finally:
        srv.stop()
