"""The HTTP contract (API.md) through TestClient, except creating plans (test_plans_api.py):
health, robot, pose analysis, suitability, maps, and every documented client error."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.main import create_app
from dynamics.impact import Gun
from dynamics.pose_analysis import analyse_pose
from dynamics.robot import paper_robot
from dynamics.vibration_map import MapGrid, build_map
from planner.pattern import pattern_from_dict
from planner.suitability import assess_holes

REACHABLE = {"id": "near", "position": [0.8, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}
FAR = {"id": "far", "position": [3.0, 0.0, 0.0]}
JSON = {"content-type": "application/json"}


@pytest.fixture(scope="module")
def map_file(tmp_path_factory):
    """A coarse (30 deg) map of the default robot and gun: quick to build, same contract."""
    path = tmp_path_factory.mktemp("map") / "map30.npz"
    build_map(grid=MapGrid.from_step_deg(30.0), workers=1).save(path)
    return path


def make_client(tmp_path, map_file, **overrides) -> TestClient:
    settings = Settings(data_dir=tmp_path, map_file=map_file, **{"warm_pool": False, **overrides})
    return TestClient(create_app(settings), raise_server_exceptions=False)


@pytest.fixture(scope="module")
def client(tmp_path_factory, map_file):
    with make_client(tmp_path_factory.mktemp("data"), map_file) as c:
        c.app.state.service.maps.wait(30)
        yield c


def error_of(response, status: int, code: str) -> dict:
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message", "details"}
    assert body["error"]["code"] == code
    assert isinstance(body["error"]["message"], str) and body["error"]["message"]
    return body["error"]


# -- health, robot, analysis -----------------------------------------------------------------
def test_health_and_readiness(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json() == {"status": "ready"}


def test_readiness_waits_for_the_planner_workers(tmp_path, map_file):
    from planner import leg_pool

    leg_pool.shutdown_pool()
    with make_client(tmp_path, map_file, warm_pool=True) as c:
        c.app.state.service.maps.wait(30)
        state = c.app.state.service
        if not state.workers_ready.is_set():  # building the solvers takes seconds
            error_of(c.get("/readyz"), 503, "not_ready")
        assert state.workers_ready.wait(120)
        assert c.get("/readyz").json() == {"status": "ready"}
        pool = leg_pool._POOL
        assert pool is not None and len(pool._processes) == pool._max_workers
    assert leg_pool._POOL is None  # shutdown stops the workers


def test_readiness_is_503_when_the_map_cannot_be_loaded(tmp_path):
    bad = tmp_path / "not_a_map.npz"
    bad.write_bytes(b"garbage")
    with make_client(tmp_path, bad) as c:
        c.app.state.service.maps.wait(30)
        assert c.get("/healthz").status_code == 200
        error_of(c.get("/readyz"), 503, "map_file_error")
        error_of(c.post("/v1/suitability", json={"holes": [REACHABLE]}), 503, "map_file_error")


def test_robot_is_the_model_in_use(client):
    body = client.get("/v1/robot").json()
    robot = paper_robot()
    assert body["name"] == robot.name and body["n_dof"] == 3
    assert [link["mass_kg"] for link in body["links"]] == robot.masses.tolist()
    assert body["links"][2]["inertia_kgm2"] == robot.inertia[2].tolist()
    assert body["limits"] == robot.limits.to_dict()
    assert body["stiffness_nm_per_rad"] == robot.stiffness.tolist()
    assert body["gravity_m_s2"] == robot.gravity


def test_pose_analysis_is_the_core_analysis(client):
    q, qd, qdd = [0.2, -0.4, 1.3], [0.1, 0.2, -0.3], [1.0, 0.0, 2.0]
    gun = {"force_n": 1000.0, "direction": [0.0, 1.0, 0.0]}
    got = client.post("/v1/analysis/pose", json={"q": q, "qd": qd, "qdd": qdd, "gun": gun})
    assert got.status_code == 200, got.text
    want = analyse_pose(paper_robot(), q, qd, qdd, Gun(**gun)).to_dict()
    assert got.json() == json.loads(json.dumps(want))
    rest = client.post("/v1/analysis/pose", json={"q": q}).json()
    assert rest == json.loads(json.dumps(analyse_pose(paper_robot(), q, gun=Gun()).to_dict()))
    freqs = rest["natural_frequencies_hz"]
    assert freqs == sorted(freqs)


def test_pose_analysis_that_overflows_is_a_client_error(client):
    err = error_of(client.post("/v1/analysis/pose", json={"q": [0, 0, 0], "qd": [1e200, 0, 0]}),
                   422, "invalid_request")
    assert "not finite" in err["message"]


# -- suitability and the map -------------------------------------------------------------------
def test_suitability_is_the_core_verdict_in_request_order(client, map_file):
    body = {"holes": [FAR, REACHABLE, {**REACHABLE, "id": "n2", "position": [0.6, 0.3, -0.2]}]}
    got = client.post("/v1/suitability", json=body)
    assert got.status_code == 200, got.text
    holes = got.json()["holes"]
    assert [h["id"] for h in holes] == ["far", "near", "n2"]
    assert holes[0]["class"] == "unreachable" and holes[0]["q"] is None
    assert holes[0]["reason"]
    vmap = client.app.state.service.maps.get()
    want = assess_holes(paper_robot(), pattern_from_dict(body), vmap=vmap)
    assert holes == json.loads(json.dumps([v.to_dict() for v in want]))


def test_map_metadata_and_slice(client):
    meta = client.get("/v1/maps/default").json()
    assert meta["grid"] and meta["robot"]["name"] == paper_robot().name
    assert "peak_tip_deflection" in meta["fields"]
    assert len(meta["statistics"]["percentiles"]) == len(
        meta["statistics"]["values"]["peak_tip_deflection"])
    png = client.get("/v1/maps/default/slice.png", params={"theta1_deg": 90,
                                                           "quantity": "peak_tip_deflection"})
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    error_of(client.get("/v1/maps/default/slice.png", params={"quantity": "nope"}), 422,
             "invalid_request")


# -- the bad inputs of API.md ------------------------------------------------------------------
def test_invalid_json_is_422(client):
    err = error_of(client.post("/v1/suitability", content=b'{"holes": [', headers=JSON),
                   422, "invalid_request")
    assert err["details"][0]["type"] == "json_invalid"


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_are_422_with_their_path(client, token):
    body = '{"holes": [{"id": "a", "position": [0.8, ' + token + ', 0.0]}]}'
    err = error_of(client.post("/v1/suitability", content=body.encode(), headers=JSON),
                   422, "invalid_request")
    assert err["details"][0]["path"] == ["holes", 0, "position", 1]
    assert err["details"][0]["field"] == "holes[0].position[1]"


def test_every_invalid_field_gets_its_own_detail(client):
    body = {"holes": [{"id": 7, "position": [0, 0]}], "frame": {"rpy": "x"}, "extra": 1}
    err = error_of(client.post("/v1/suitability", json=body), 422, "invalid_request")
    paths = {tuple(d["path"]) for d in err["details"]}
    assert paths == {("holes", 0, "id"), ("holes", 0, "position"), ("frame", "rpy"), ("extra",)}


@pytest.mark.parametrize(("hole2", "field"), [
    ({"id": "near", "position": [0.7, 0, 0]}, "holes[1].id"),  # duplicate id
    ({"id": "b", "position": [0.7, 0, 0], "normal": [0, 0, 2]}, "holes[1].normal"),
])
def test_the_cores_pattern_rules_are_applied(client, hole2, field):
    err = error_of(client.post("/v1/suitability", json={"holes": [REACHABLE, hole2]}), 422,
                   "invalid_request")
    assert err["details"][0]["field"] == field and "index 1" in err["message"]


def test_wrong_content_type_is_415(client):
    error_of(client.post("/v1/suitability", content=json.dumps({"holes": [REACHABLE]}),
                         headers={"content-type": "text/plain"}), 415, "unsupported_media_type")
    error_of(client.post("/v1/analysis/pose", data={"q": "1"}), 415, "unsupported_media_type")


def test_more_holes_than_allowed_is_413(client):
    holes = [{"id": f"h{i}", "position": [0.8, 0.0, 0.0]} for i in range(5001)]
    holes[3]["position"] = "bad"  # the count is judged first
    err = error_of(client.post("/v1/suitability", json={"holes": holes}), 413, "too_large")
    assert err["details"][0]["max_holes"] == 5000


def test_a_6_mb_body_is_413_by_content_length(client):
    body = b'{"holes": [' + b" " * 6_000_000 + b"]}"
    error_of(client.post("/v1/suitability", content=body, headers=JSON), 413, "too_large")


def test_a_6_mb_streamed_body_without_length_is_413(client):
    def chunks():  # no Content-Length: chunked transfer (test_server.py: over a real socket)
        for _ in range(60):
            yield b" " * 100_000

    err = error_of(client.post("/v1/plans", content=chunks(), headers=JSON), 413, "too_large")
    assert "limit" in err["message"]


def test_a_body_just_under_the_limit_is_read(tmp_path, map_file):
    with make_client(tmp_path, map_file, max_body_bytes=2000) as c:
        body = json.dumps({"q": [0.0, 0.0, 0.0]}).ljust(2000).encode()
        assert c.post("/v1/analysis/pose", content=body, headers=JSON).status_code == 200
        error_of(c.post("/v1/analysis/pose", content=body + b" ", headers=JSON), 413,
                 "too_large")


def test_unknown_ids_and_routes_are_404(client):
    error_of(client.get("/v1/plans/no-such-plan"), 404, "not_found")
    error_of(client.get("/v1/plans/no-such-plan/trajectory"), 404, "not_found")
    error_of(client.get("/v1/plans/no-such-plan/plot.png"), 404, "not_found")
    error_of(client.get("/v1/nothing"), 404, "not_found")
    error_of(client.delete("/v1/robot"), 405, "method_not_allowed")


def test_bad_query_parameters_are_422(client):
    for params in ({"rate_hz": 5}, {"rate_hz": 2000}, {"rate_hz": "nan"}, {"format": "xml"}):
        err = error_of(client.get("/v1/plans/x/trajectory", params=params), 422,
                       "invalid_request")
        assert err["details"][0]["location"] == "query"


def test_an_api_key_guards_the_posts(tmp_path, map_file):
    with make_client(tmp_path, map_file, api_key="s3cret") as c:
        pose = {"q": [0.0, 0.0, 0.0]}
        error_of(c.post("/v1/analysis/pose", json=pose), 401, "unauthorized")
        bad = {"Authorization": "Bearer wrong"}
        r = c.post("/v1/analysis/pose", json=pose, headers=bad)
        error_of(r, 401, "unauthorized")
        assert r.headers["www-authenticate"] == "Bearer"
        # refused before the body is judged
        error_of(c.post("/v1/analysis/pose", content=b"{", headers={**JSON, **bad}), 401,
                 "unauthorized")
        ok = c.post("/v1/analysis/pose", json=pose, headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 200
        assert c.get("/v1/robot").status_code == 200  # reading needs no key


def test_error_details_are_strict_json(client):
    body = '{"holes": [{"id": "a", "position": [0.8, 0, 0], "normal": [NaN, 0, 1]}]}'
    r = client.post("/v1/suitability", content=body.encode(), headers=JSON)
    json.loads(r.text, parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))


# -- the OpenAPI document ----------------------------------------------------------------------
def test_openapi_describes_every_endpoint_and_its_errors(client):
    doc = client.get("/openapi.json").json()
    paths = doc["paths"]
    for path in ("/healthz", "/readyz", "/v1/robot", "/v1/analysis/pose", "/v1/suitability",
                 "/v1/plans", "/v1/plans/{plan_id}", "/v1/plans/{plan_id}/trajectory",
                 "/v1/plans/{plan_id}/plot.png", "/v1/maps/default",
                 "/v1/maps/default/slice.png"):
        assert path in paths, path
    assert "HTTPValidationError" not in doc["components"]["schemas"]
    for path, ops in paths.items():
        for method, op in ops.items():
            for status, resp in op["responses"].items():
                if status.startswith(("4", "5")):
                    ref = resp["content"]["application/json"]["schema"]["$ref"]
                    assert ref.endswith("/Error"), (method, path, status)
    post = paths["/v1/plans"]["post"]["responses"]
    assert {"201", "202", "413", "415", "422", "503"} <= set(post)
    assert {"get_plan", "download_trajectory", "download_trajectory_csv",
            "plot_plan"} == set(post["201"]["links"])
    plan = doc["components"]["schemas"]["Plan"]
    assert set(plan["required"]) == {"id", "created", "status", "progress", "error", "request",
                                     "summary", "order", "holes", "rejected", "links"}
    verdict = doc["components"]["schemas"]["HoleVerdictOut"]
    assert "class" in verdict["properties"] and "class" in verdict["required"]


def test_request_defaults_come_from_the_core(client):
    doc = client.get("/openapi.json").json()["components"]["schemas"]
    gun = doc["Gun"]["properties"]
    assert gun["force_n"]["default"] == Gun().force_n
    assert gun["blows"]["default"] == Gun().blows
    assert math.isclose(gun["pulse_width_s"]["default"], Gun().pulse_width_s)
    assert np.isfinite(doc["PlanOptions"]["properties"]["time_limit_s"]["default"])


def test_one_schema_per_model_and_readable_operation_ids(client):
    doc = client.get("/openapi.json").json()
    names = set(doc["components"]["schemas"])
    assert not {n for n in names if n.endswith(("-Input", "-Output"))}
    assert {"Plan", "PlanRequest", "TrajectoryColumns", "JointTrajectory", "HoleEvent"} <= names
    ops = {op["operationId"] for item in doc["paths"].values() for op in item.values()}
    assert {"create_plan", "get_plan", "list_plans", "download_trajectory",
            "download_trajectory_csv", "plot_plan", "plan_series", "plan_arm", "get_robot",
            "identify", "record_plot", "analyse_pose", "assess_suitability", "get_map",
            "get_map_slice", "map_slice_data", "get_health", "get_readiness",
            "advise_placement", "advise_blow_rate", "service_info", "list_examples",
            "get_example", "pattern_csv"} == ops
    for item in doc["paths"].values():
        for op in item.values():
            assert "200" in op["responses"] or "201" in op["responses"]
            for status, resp in op["responses"].items():
                assert resp.get("content"), (op["operationId"], status)  # schema and type


def test_security_is_declared_only_when_a_key_is_configured(tmp_path, map_file):
    def doc_of(**settings):
        return create_app(Settings(data_dir=tmp_path, map_file=map_file, warm_pool=False,
                                   **settings)).openapi()

    open_doc = doc_of()
    assert "securitySchemes" not in open_doc["components"]
    for item in open_doc["paths"].values():
        for op in item.values():
            assert "security" not in op and "401" not in op["responses"]
    keyed = doc_of(api_key="s3cret")
    assert keyed["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
    for path, item in keyed["paths"].items():
        for method, op in item.items():
            assert ("security" in op) == (method == "post"), (method, path)
            assert ("401" in op["responses"]) == (method == "post"), (method, path)


def test_schema_bounds_are_the_validation_bounds(client):
    """Each bound the schema states is the one the server applies: the value just inside is
    accepted, the value just outside refused, for the numbers a client can get wrong."""
    doc = client.get("/openapi.json").json()["components"]["schemas"]
    gun = doc["Gun"]["properties"]
    assert gun["force_n"]["exclusiveMinimum"] == 0 and gun["blows"]["minimum"] == 1
    assert gun["blows"]["maximum"] == 10_000 and gun["damping_ratio"]["exclusiveMaximum"] == 1
    assert doc["Hole"]["properties"]["id"]["minLength"] == 1
    options = doc["PlanOptions"]["properties"]
    assert options["time_limit_s"]["exclusiveMinimum"] == 0
    assert options["vibration_weight"]["minimum"] == 0
    for gun_field, inside, outside in (("blows", 10_000, 10_001), ("blows", 1, 0),
                                       ("damping_ratio", 0.0, -1e-9),
                                       ("damping_ratio", 0.999, 1.0),
                                       ("force_n", 1e-6, 0.0)):
        def post(value, field=gun_field):
            # at 100 Hz, 10 000 blows stay inside the sampling budget (samples per rivet, 413)
            return client.post("/v1/suitability", json={"holes": [REACHABLE],
                                                        "gun": {field: value,
                                                                "frequency_hz": 100.0}})
        assert post(inside).status_code == 200, (gun_field, inside)
        error_of(post(outside), 422, "invalid_request")
    for hid in ("", " "):
        error_of(client.post("/v1/suitability", json={"holes": [{**REACHABLE, "id": hid}]}),
                 422, "invalid_request")
    error_of(client.get("/v1/plans/x/trajectory", params={"rate_hz": 9.99}), 422,
             "invalid_request")


def test_request_models_carry_every_field_of_the_core_types():
    from dataclasses import fields

    from app import schemas
    from planner.request import PlanOptions

    assert set(schemas.Gun.model_fields) == {f.name for f in fields(Gun)}
    assert set(schemas.PlanOptions.model_fields) == {f.name for f in fields(PlanOptions)}
    assert set(schemas.Limits.model_fields) == set(paper_robot().limits.names())


def test_joint_names_and_base_frame_settings(monkeypatch):
    monkeypatch.setenv("RIVETPLAN_JOINT_NAMES", "shoulder, upper_arm,forearm")
    monkeypatch.setenv("RIVETPLAN_BASE_FRAME", "cell/base")
    s = Settings()
    assert s.joint_names == ("shoulder", "upper_arm", "forearm") and s.base_frame == "cell/base"
    monkeypatch.setenv("RIVETPLAN_JOINT_NAMES", "a,a,b")
    with pytest.raises(ValueError, match="3 distinct non-empty names"):
        Settings()
    monkeypatch.setenv("RIVETPLAN_JOINT_NAMES", "")
    assert Settings().joint_names is None


def test_a_summary_stored_before_settling_time_existed_still_adds_up():
    from app.schemas import Summary, plan_body

    old = {"n_holes": 1, "n_planned": 1, "n_rejected": 0, "cycle_time_s": 3.0,
           "motion_time_s": 1.0, "riveting_time_s": 0.5, "max_abs_torque_nm": [1.0, 1.0, 1.0],
           "max_abs_rigid_torque_nm": [1.0, 1.0, 1.0], "max_tip_deflection_m": 1e-3,
           "max_residual_vibration_m": 1e-5, "solve_time_s": 0.1}
    body = plan_body("p", None, "done", 1.0, {}, {"summary": old}, None)
    assert Summary.model_validate(body["summary"]).settling_time_s == 1.5
