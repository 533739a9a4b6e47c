"""The API the web page reads beyond API.md (TestClient): the series (bounded, an envelope that
keeps every extreme), the arm (the core's forward kinematics), the map slice as numbers, the
examples, CSV patterns read by the core, the service's facts; and the page and its vendored
plotly.js served from the installed package."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app import series
from app.config import Settings
from app.main import create_app
from app.store import decode_trajectory
from dynamics.kinematics import fk, jacobian
from dynamics.robot import paper_robot
from dynamics.vibration_map import MapGrid, build_map
from planner.pattern import pattern_from_dict

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ROBOT = paper_robot()


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    path = tmp_path_factory.mktemp("map") / "map30.npz"
    build_map(grid=MapGrid.from_step_deg(30.0), workers=1).save(path)
    settings = Settings(data_dir=tmp_path_factory.mktemp("data"), map_file=path,
                        warm_pool=False)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        c.app.state.service.maps.wait(30)
        yield c


@pytest.fixture(scope="module")
def plan(client):
    body = json.loads((EXAMPLES / "flat_panel.json").read_text())
    body["holes"] = body["holes"][:8]
    body["options"] = {"timing": "toppra"}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def stored_trajectory(client, plan_id):
    return decode_trajectory(client.app.state.service.store.trajectory(plan_id))


def test_series_is_bounded_and_keeps_every_extreme(client, plan):
    traj = stored_trajectory(client, plan["id"])
    r = client.get(f"/v1/plans/{plan['id']}/series", params={"points": 200})
    assert r.status_code == 200, r.text
    s = r.json()
    full = traj.sample(series.series_rate(traj.duration))
    assert s["rate_hz"] == full.rate_hz and len(full.t) > 200  # a reduced series
    assert s["reduced"] and len(s["t"]) <= 200
    for name in series.SERIES_CHANNELS:
        got = np.array(s[name])
        want = getattr(full, name)
        assert got.shape == (len(s["t"]), 3), name
        np.testing.assert_allclose(got.max(axis=0), want.max(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.min(axis=0), want.min(axis=0), rtol=0, atol=1e-12)
    tip = np.linalg.norm(np.einsum("nij,nj->ni", jacobian(ROBOT, full.q), full.deflection), axis=1)
    assert max(s["tip_deflection_m"]) == pytest.approx(tip.max(), rel=1e-12)
    assert np.all(np.diff(s["t"]) >= 0) and s["t"][0] == 0.0
    assert s["t"][-1] == pytest.approx(traj.duration)
    assert set(s["phase"]) <= {"move", "rivet"} and max(s["hole"]) == len(plan["order"]) - 1


def test_series_window_holds_the_samples_of_the_window(client, plan):
    h = plan["holes"][2]
    r = client.get(f"/v1/plans/{plan['id']}/series",
                   params={"points": 5000, "t_start": h["arrival_s"], "t_end": h["departure_s"]})
    s = r.json()
    assert r.status_code == 200 and not s["reduced"]
    t = np.array(s["t"])
    assert t[0] >= h["arrival_s"] and t[-1] <= h["departure_s"]
    assert np.all(np.diff(t) == pytest.approx(1 / s["rate_hz"]))
    assert set(s["phase"]) == {"rivet"} and set(s["hole"]) == {2}
    assert max(abs(v) for row in s["tau_impact"] for v in row) > 0


@pytest.mark.parametrize("params", [{"points": 99}, {"points": 5001}, {"t_start": 5, "t_end": 1},
                                    {"t_start": "nan"}])
def test_series_refuses_what_it_cannot_bound(client, plan, params):
    r = client.get(f"/v1/plans/{plan['id']}/series", params=params)
    assert r.status_code == 422, r.text
    assert r.json()["error"]["code"] == "invalid_request"


def test_series_and_arm_of_an_unknown_plan_are_404(client):
    for what in ("series", "arm"):
        assert client.get(f"/v1/plans/nope/{what}").status_code == 404


def test_arm_is_the_core_forward_kinematics(client, plan):
    r = client.get(f"/v1/plans/{plan['id']}/arm", params={"frames": 50})
    assert r.status_code == 200, r.text
    a = r.json()
    assert len(a["t"]) == 50 and a["t"][-1] == pytest.approx(a["duration_s"])
    q = np.array(a["q"])
    pts = np.array(a["points_m"])
    assert pts.shape == (50, 4, 3)
    np.testing.assert_allclose(pts[:, 3], fk(ROBOT, q), atol=1e-12)
    # at a hole's fire time the tool is on the hole
    pattern = pattern_from_dict({k: plan["request"][k] for k in ("holes", "frame", "gun")})
    assert a["hole_ids"] == list(pattern.ids)
    np.testing.assert_allclose(a["hole_positions_m"], pattern.positions_base(), atol=1e-12)
    traj = client.app.state.service.store.trajectory(plan["id"])
    h = plan["holes"][0]
    qh = decode_trajectory(traj).evaluate([h["fire_s"]])[0][0]
    where = dict(zip(a["hole_ids"], a["hole_positions_m"], strict=True))
    np.testing.assert_allclose(fk(ROBOT, qh), where[h["id"]], atol=1e-6)
    assert client.get(f"/v1/plans/{plan['id']}/arm", params={"frames": 2001}).status_code == 422


def test_map_slice_numbers_are_the_maps(client):
    vmap = client.app.state.service.maps.get()
    r = client.get("/v1/maps/default/slice", params={"theta1_deg": 60,
                                                     "quantity": "frequency_2"})
    assert r.status_code == 200, r.text
    s = r.json()
    sl = vmap.slice(math.radians(60), "frequency_2")
    np.testing.assert_allclose(s["values"], sl.values.T)
    assert s["unit"] == "Hz" and s["theta2_deg"] == pytest.approx(np.degrees(sl.theta2))
    assert s["theta1_grid_deg"] == pytest.approx(np.degrees(vmap.grid.angles(0)))
    assert s["percentile_90"] <= s["percentile_99"]
    bad = client.get("/v1/maps/default/slice", params={"quantity": "colour"})
    assert bad.status_code == 422 and bad.json()["error"]["details"][0]["field"] == "quantity"


def test_examples_are_listed_and_served(client):
    names = {e["name"]: e["n_holes"] for e in client.get("/v1/examples").json()["examples"]}
    assert names == {"flat_panel": 243, "curved_panel": 271}
    flat = client.get("/v1/examples/flat_panel").json()
    assert flat["holes"] == json.loads((EXAMPLES / "flat_panel.json").read_text())["holes"]
    assert client.get("/v1/examples/nope").status_code == 404


def test_csv_patterns_are_read_by_the_core(client):
    text = "id,x,y,z,nx,ny,nz\na,100,0,0,0,0,1\nb,120,0,0,,,\n"
    r = client.post("/v1/patterns/csv", params={"unit": "mm"}, content=text,
                    headers={"content-type": "text/csv"})
    assert r.status_code == 200, r.text
    holes = r.json()["holes"]
    assert holes[0]["position"] == pytest.approx([0.1, 0.0, 0.0])
    assert holes[0]["normal"] == [0.0, 0.0, 1.0] and holes[1]["normal"] is None
    bad = client.post("/v1/patterns/csv", content="id,x,y,z\na,1,zz,3\n",
                      headers={"content-type": "text/csv"})
    assert bad.status_code == 422
    assert bad.json()["error"]["message"] == "line 2: y must be a number, got 'zz'"
    assert bad.json()["error"]["details"][0]["field"] == "csv"
    assert client.post("/v1/patterns/csv", content="x", headers={
        "content-type": "application/json"}).status_code == 415
    assert client.post("/v1/patterns/csv", content=b"\xff\xfe", headers={
        "content-type": "text/csv"}).status_code == 422
    assert client.post("/v1/patterns/csv", params={"unit": "km"}, content=text, headers={
        "content-type": "text/csv"}).status_code == 422


def test_csv_patterns_need_the_key_when_one_is_set(tmp_path):
    settings = Settings(data_dir=tmp_path, api_key="k", warm_pool=False)
    with TestClient(create_app(settings)) as c:
        r = c.post("/v1/patterns/csv", content="a,1,2,3\n", headers={"content-type": "text/csv"})
        assert r.status_code == 401
        assert c.get("/v1/service").json()["auth_required"] is True
        ok = c.post("/v1/patterns/csv", content="a,1,2,3\n",
                    headers={"content-type": "text/csv", "authorization": "Bearer k"})
        assert ok.status_code == 200


def test_service_facts(client):
    s = client.get("/v1/service").json()
    assert s["auth_required"] is False and s["timings"] == ["ocp", "ruckig", "toppra"]
    assert s["gun_defaults"]["force_n"] == 1300.0 and s["csv_units"] == ["m", "mm"]


def test_the_page_and_its_plotly_come_from_the_package(client):
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert '<script src="/web/vendor/plotly.min.js">' in page.text
    assert "http://" not in page.text and "https://" not in page.text  # nothing from outside
    js = client.get("/web/app.js")
    assert js.status_code == 200 and "https://" not in js.text
    plotly_js = client.get("/web/vendor/plotly.min.js")
    assert plotly_js.status_code == 200 and b"plotly.js v" in plotly_js.content[:200]
    lic = client.get("/web/vendor/plotly-LICENSE.txt")
    assert lic.status_code == 200 and ("MIT" in lic.text or "Permission is hereby" in lic.text)
    assert client.get("/web/nope.js").status_code == 404


def test_openapi_describes_the_new_endpoints(client):
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/v1/plans/{plan_id}/series", "/v1/plans/{plan_id}/arm", "/v1/maps/default/slice",
              "/v1/examples", "/v1/examples/{name}", "/v1/patterns/csv", "/v1/service"):
        assert p in paths, p
    assert "/" not in paths  # the page is not part of the API
    params = {p["name"]: p for p in paths["/v1/plans/{plan_id}/series"]["get"]["parameters"]}
    assert params["points"]["schema"]["maximum"] == series.MAX_POINTS
