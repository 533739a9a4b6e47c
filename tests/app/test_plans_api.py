"""Plans over HTTP (TestClient): create, get, list, download in three formats (each passing
the planner's validator), plots, background plans with progress, timeouts."""

from __future__ import annotations

import io
import json
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app import formats
from app.config import Settings
from app.main import create_app
from app.store import decode_trajectory
from dynamics.robot import Limits, paper_robot
from dynamics.vibration_map import MapGrid, build_map
from planner.trajectory import PlanTrajectory
from planner.validate import validate_trajectory

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ROBOT = paper_robot()
TIMING = "toppra"  # quick, and holds the torque limits by construction
UNREACHABLE = {"id": "far-away", "position": [5.0, 5.0, 5.0], "normal": [0.0, 0.0, 1.0]}


def example(n: int, name: str = "flat_panel.json") -> dict:
    pattern = json.loads((EXAMPLES / name).read_text())
    pattern["holes"] = pattern["holes"][:n]
    return pattern


def small_request(n: int = 6, **options) -> dict:
    body = example(n)
    body["holes"].append(UNREACHABLE)
    body["options"] = {"timing": TIMING, **options}
    return body


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    path = tmp_path_factory.mktemp("map") / "map30.npz"
    build_map(grid=MapGrid.from_step_deg(30.0), workers=1).save(path)
    settings = Settings(data_dir=tmp_path_factory.mktemp("data"), map_file=path,
                        background_above_holes=40)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        c.app.state.service.maps.wait(30)
        yield c


@pytest.fixture(scope="module")
def planned(client):
    response = client.post("/v1/plans", json=small_request())
    assert response.status_code == 201, response.text
    return response


class Samples:
    """Downloaded samples as the validator's Trajectory: each time reads the nearest sample;
    jerk is the slope of qdd between samples (qdd is piecewise linear, so this bounds the
    true jerk from below by the mean value theorem, and never exceeds its maximum)."""

    def __init__(self, t, q, qd, qdd):
        self.t, self.q, self.qd, self.qdd = (np.asarray(a, dtype=float) for a in (t, q, qd, qdd))
        dt = np.diff(self.t)[:, None]
        slope = np.divide(np.diff(self.qdd, axis=0), dt, out=np.zeros_like(dt * self.qdd[1:]),
                          where=dt > 1e-9)
        self.jerk = np.vstack([slope, np.zeros((1, 3))])

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def evaluate(self, t):
        k = np.clip(np.searchsorted(self.t, np.asarray(t, dtype=float), side="right") - 1, 0,
                    self.t.size - 1)
        return self.q[k], self.qd[k], self.qdd[k], self.jerk[k]


def assert_valid(samples: Samples, start_q, limits: Limits) -> None:
    report = validate_trajectory(samples, ROBOT, limits, current_q=start_q)
    assert report.ok, report.message()


def test_a_plan_is_created_with_its_location_and_defaults_filled_in(planned):
    plan = planned.json()
    assert planned.headers["location"] == f"/v1/plans/{plan['id']}"
    assert plan["status"] == "done" and plan["progress"] == 1.0 and plan["error"] is None
    assert plan["links"] == {"self": f"/v1/plans/{plan['id']}",
                             "trajectory": f"/v1/plans/{plan['id']}/trajectory",
                             "plots": f"/v1/plans/{plan['id']}/plot.png"}
    req = plan["request"]
    assert req["gun"]["force_n"] == 1300.0 and req["start_q"] == ROBOT.home.tolist()
    assert req["limits"] == ROBOT.limits.to_dict()
    assert req["options"]["timing"] == TIMING and req["options"]["ordering"] == "optimize"
    s = plan["summary"]
    assert s["n_holes"] == 7 and s["n_planned"] + s["n_rejected"] == 7
    moving_settling_riveting = s["motion_time_s"] + s["settling_time_s"] + s["riveting_time_s"]
    assert s["cycle_time_s"] == pytest.approx(moving_settling_riveting, rel=1e-12)
    assert s["settling_time_s"] == pytest.approx(sum(h["fire_s"] - h["arrival_s"]
                                                     for h in plan["holes"]))
    assert plan["order"] == [h["id"] for h in plan["holes"]]
    arrivals = [h["arrival_s"] for h in plan["holes"]]
    assert arrivals == sorted(arrivals)
    assert all(h["departure_s"] > h["arrival_s"] for h in plan["holes"])


def test_unreachable_holes_are_rejected_not_an_error(planned):
    plan = planned.json()
    rejected = {r["id"]: r for r in plan["rejected"]}
    assert rejected["far-away"]["class"] == "unreachable"
    assert "reach" in rejected["far-away"]["reason"]
    assert "far-away" not in plan["order"]


def test_get_and_list(client, planned):
    plan = planned.json()
    got = client.get(f"/v1/plans/{plan['id']}")
    assert got.status_code == 200 and got.json() == plan
    listed = client.get("/v1/plans").json()["plans"]
    mine = [p for p in listed if p["id"] == plan["id"]]
    assert mine == [{"id": plan["id"], "created": plan["created"], "status": "done",
                     "summary": plan["summary"]}]
    created = [p["created"] for p in listed]
    assert created == sorted(created, reverse=True)


@pytest.mark.parametrize("rate_hz", [100.0, 250.0, 1000.0])
def test_downloads_are_the_planned_trajectory_and_pass_the_validator(client, planned, rate_hz):
    plan = planned.json()
    url = f"/v1/plans/{plan['id']}/trajectory"
    stored = client.app.state.service.store.trajectory(plan["id"])
    want = decode_trajectory(stored).sample(rate_hz)
    limits = Limits(**plan["request"]["limits"])
    start = plan["request"]["start_q"]

    r = client.get(url, params={"format": "json", "rate_hz": rate_hz})
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    assert r.headers["content-disposition"].startswith("attachment; filename=")
    got = formats.read_json(r.content)
    assert got.rate_hz == rate_hz
    for name in ("t", *got.CHANNELS):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert list(got.phase) == list(want.phase) and list(got.hole) == list(want.hole)
    assert set(got.hole[got.phase == "rivet"]) == set(range(len(plan["order"])))
    assert_valid(Samples(got.t, got.q, got.qd, got.qdd), start, limits)

    r = client.get(url, params={"format": "csv", "rate_hz": rate_hz})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    got = formats.read_csv(r.content, rate_hz)
    np.testing.assert_array_equal(got.q, want.q)
    np.testing.assert_array_equal(got.tau_total, want.tau_total)
    assert_valid(Samples(got.t, got.q, got.qd, got.qdd), start, limits)

    r = client.get(url, params={"format": "joint_trajectory", "rate_hz": rate_hz})
    assert r.status_code == 200
    jt = formats.read_joint_trajectory(r.content)
    assert jt["joint_names"] == ("j1", "j2", "j3") and jt["frame_id"] == "base_link"
    assert jt["effort"].shape == (len(want), 0)  # effort=none by default
    assert_valid(Samples(jt["t"], jt["q"], jt["qd"], jt["qdd"]), start, limits)
    events = formats.read_events(r.content)
    assert [e.id for e in events] == plan["order"] and [e.index for e in events] == list(
        range(len(plan["order"])))
    for e, h in zip(events, plan["holes"], strict=True):
        assert (e.arrival_s, e.fire_s, e.departure_s) == (h["arrival_s"], h["fire_s"],
                                                          h["departure_s"])
    for effort, channel in (("rigid", want.tau_rigid), ("total", want.tau_total)):
        r = client.get(url, params={"format": "joint_trajectory", "rate_hz": rate_hz,
                                    "effort": effort})
        np.testing.assert_array_equal(formats.read_joint_trajectory(r.content)["effort"],
                                      channel)
    assert client.get(f"{url}.csv", params={"rate_hz": rate_hz}).content == client.get(
        url, params={"format": "csv", "rate_hz": rate_hz}).content


def test_joint_names_are_chosen_per_request_and_checked(client, planned):
    url = f"/v1/plans/{planned.json()['id']}/trajectory"
    names = ["shoulder_pan", "shoulder_lift", "elbow"]
    r = client.get(url, params={"format": "joint_trajectory", "joint_names": names})
    assert r.status_code == 200 and r.json()["joint_names"] == names
    for bad in (["a", "a", "b"], ["a", "b"], ["a", "b c", "d"]):
        r = client.get(url, params={"format": "joint_trajectory", "joint_names": bad})
        assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_request", bad


def test_downloads_are_gzipped_when_accepted(client, planned):
    url = f"/v1/plans/{planned.json()['id']}/trajectory"
    zipped = client.get(url, headers={"accept-encoding": "gzip"})
    assert zipped.headers["content-encoding"] == "gzip"
    plain = client.get(url, headers={"accept-encoding": "identity"})
    assert "content-encoding" not in plain.headers
    assert plain.content == zipped.content  # httpx decodes the gzip


@pytest.mark.parametrize("fmt", ["json", "joint_trajectory", "csv"])
def test_downloads_sampled_once_or_per_column_are_the_same_bytes(client, planned, fmt,
                                                                 monkeypatch):
    """Up to RIVETPLAN_DOWNLOAD_SPOOL_SAMPLES rows a download samples the plan once (its
    later columns in temporary files); above, once per column. The same document either way."""
    url = f"/v1/plans/{planned.json()['id']}/trajectory"
    params = {"format": fmt, "rate_hz": 100}
    spooled = client.get(url, params=params)
    state = client.app.state.service
    passes = []
    real = PlanTrajectory.iter_sample

    def counted(self, *args, **kwargs):
        passes.append(1)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(PlanTrajectory, "iter_sample", counted)
    again = client.get(url, params=params)
    monkeypatch.setattr(state, "settings",
                        state.settings.model_copy(update={"download_spool_samples": 0}))
    once_per_column = len(passes)
    resampled = client.get(url, params=params)
    assert spooled.status_code == again.status_code == resampled.status_code == 200
    assert resampled.content == spooled.content == again.content
    assert once_per_column == 1
    per_column = {"json": 11, "joint_trajectory": 3, "csv": 1}[fmt]  # t or the points first
    assert len(passes) - once_per_column == per_column


@pytest.mark.parametrize("kind", ["order", "torques", "deflection"])
def test_plots_are_pngs(client, planned, kind):
    r = client.get(f"/v1/plans/{planned.json()['id']}/plot.png", params={"kind": kind})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.content[:8] == b"\x89PNG\r\n\x1a\n"
    from matplotlib.image import imread

    assert imread(io.BytesIO(r.content), format="png").shape[0] > 400


def test_nothing_plannable_is_422_unreachable(client):
    r = client.post("/v1/plans", json={"holes": [UNREACHABLE], "options": {"timing": TIMING}})
    assert r.status_code == 422 and r.json()["error"]["code"] == "unreachable"
    assert r.json()["error"]["details"][0]["id"] == "far-away"


def test_a_start_outside_the_joint_range_is_422_infeasible(client):
    r = client.post("/v1/plans", json={**small_request(2), "start_q": [0.0, 0.0, 4.0]})
    assert r.status_code == 422 and r.json()["error"]["code"] == "infeasible"


def test_bad_options_are_422_from_the_core(client):
    r = client.post("/v1/plans", json=small_request(2, time_limit_s=-1.0))
    assert r.status_code == 422 and r.json()["error"]["details"][0]["field"] == \
        "options.time_limit_s"
    r = client.post("/v1/plans", json=small_request(2, timing="fastest"))
    assert r.status_code == 422 and r.json()["error"]["details"][0]["path"] == \
        ["options", "timing"]


def test_the_time_limit_is_capped_to_the_services(client):
    r = client.post("/v1/plans", json=small_request(2, time_limit_s=1e6))
    assert r.status_code == 201, r.text
    assert r.json()["request"]["options"]["time_limit_s"] == 60.0


def test_a_plan_past_its_time_limit_is_503(client):
    r = client.post("/v1/plans", json=small_request(30, time_limit_s=1e-4))
    assert r.status_code == 503 and r.json()["error"]["code"] == "timeout"


def poll(client, plan_id: str, seen: list[float], timeout_s: float = 120.0) -> dict:
    """GET the plan until it is no longer running (bounded), recording its progress."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        body = client.get(f"/v1/plans/{plan_id}").json()
        seen.append(body["progress"])
        if body["status"] != "running":
            return body
        time.sleep(0.05)
    pytest.fail(f"plan {plan_id} still running after {timeout_s} s")


def test_a_background_plan_shows_progress_then_done(client):
    r = client.post("/v1/plans", json=small_request(8, wait=False))
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["status"] == "running" and body["progress"] == 0.0 and body["summary"] is None
    assert r.headers["location"] == f"/v1/plans/{body['id']}"
    seen: list[float] = []
    done = poll(client, body["id"], seen)
    assert done["status"] == "done" and done["progress"] == 1.0, done["error"]
    assert seen == sorted(seen) and all(0.0 <= p <= 1.0 for p in seen)
    assert done["summary"]["n_holes"] == 9
    t = client.get(f"/v1/plans/{body['id']}/trajectory", params={"format": "csv"})
    assert t.status_code == 200


def test_a_large_plan_runs_in_the_background_even_when_waiting(client):
    r = client.post("/v1/plans", json=small_request(45))
    assert r.status_code == 202, r.text
    assert poll(client, r.json()["id"], [])["status"] == "done"


def test_a_background_plan_past_its_limit_fails_with_timeout(client):
    r = client.post("/v1/plans", json=small_request(30, wait=False, time_limit_s=1e-4))
    assert r.status_code == 202
    failed = poll(client, r.json()["id"], [])
    assert failed["status"] == "failed" and failed["error"]["code"] == "timeout"
    assert failed["summary"] is None and failed["order"] == []


def test_a_running_plan_has_no_trajectory_yet(client):
    store = client.app.state.service.store
    store.add_running("still-running", datetime.now(UTC), {"options": {"time_limit_s": 60.0}},
                      1, 60.0)
    r = client.get("/v1/plans/still-running/trajectory")
    assert r.status_code == 409 and r.json()["error"]["code"] == "not_done"


def test_a_plan_whose_worker_died_reads_as_failed(client):
    store = client.app.state.service.store
    old = datetime.now(UTC) - timedelta(hours=1)
    request = small_request(1)
    request["options"]["time_limit_s"] = 60.0
    store.add_running("orphan", old, request, 2, 60.0)
    body = client.get("/v1/plans/orphan").json()
    assert body["status"] == "failed" and body["error"]["code"] == "interrupted"


def test_a_small_ocp_plan(client):
    r = client.post("/v1/plans", json={**example(3), "options": {"timing": "ocp"}})
    assert r.status_code == 201, r.text
    assert {h["move_backend"] for h in r.json()["holes"]} <= {"ocp", "ruckig", "toppra"}


def test_robust_option_fires_on_the_bands_worst_case():
    """options.robust: {} plans with the default band; a band the request gives is used as
    given; both come back in the request as understood, and the robust plan waits longer."""
    from fastapi.testclient import TestClient  # noqa: PLC0415

    from app.main import create_app  # noqa: PLC0415

    body = {"holes": [{"id": f"h{i}", "position": [0.75, 0.025 * i, 0.0]} for i in range(3)],
            "options": {"timing": "ruckig"}}
    with TestClient(create_app()) as c:
        plain = c.post("/v1/plans", json=body)
        robust = c.post("/v1/plans", json={**body, "options": {"timing": "ruckig",
                                                                 "robust": {}}})
        given = c.post("/v1/plans", json={**body, "options": {
            "timing": "ruckig", "robust": {"stiffness_rel": [0.01, 0.02, 0.03]}}})
        bad = c.post("/v1/plans", json={**body, "options": {"robust": {"zeta_min": 2}}})
    assert plain.status_code == robust.status_code == given.status_code == 201, robust.text
    assert robust.json()["request"]["options"]["robust"] == {
        "stiffness_rel": 0.05, "zeta_min": 0.015, "zeta_max": 0.03}
    assert given.json()["request"]["options"]["robust"]["stiffness_rel"] == [0.01, 0.02, 0.03]
    assert (robust.json()["summary"]["cycle_time_s"]
            > plain.json()["summary"]["cycle_time_s"])
    assert bad.status_code == 422
