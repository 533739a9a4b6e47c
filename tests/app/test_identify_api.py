"""Identification through HTTP and the CLI: POST /v1/robot/identify (200, 422 naming record and
field, 413), its PNG, GET /v1/robot's fingerprint, RIVETPLAN_ROBOT_FILE (and a service that
refuses a map of another robot), `rivetplan identify ...` and `map build --robot`."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from fastapi.testclient import TestClient

import app.cli as cli
from app.config import Settings
from app.main import create_app
from dynamics.identify_poses import acceptance_records
from dynamics.robot import paper_robot
from dynamics.robot_file import (
    RobotFile,
    RobotMapMismatchError,
    builtin_robot,
    map_fingerprint,
    read_robot_file,
)

PNG = b"\x89PNG\r\n\x1a\n"
JSON = {"content-type": "application/json"}
TRUTH = RobotFile(replace(paper_robot(), name="truth",
                          stiffness=[86_000.0, 71_000.0, 80_000.0]), damping_ratio=0.03)


@pytest.fixture(scope="module")
def records():
    return [r.to_dict() for r in acceptance_records(TRUTH.robot, TRUTH.damping_ratio, rng=7)]


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("d"), warm_pool=False, max_records=8,
                        max_record_samples=2000)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


def test_identify_answers_parameters_intervals_and_per_record_fit(client, records):
    r = client.post("/v1/robot/identify", json={"records": records})
    assert r.status_code == 200, r.text
    body = r.json()
    cal = body["calibration"]
    np.testing.assert_allclose(cal["stiffness_nm_per_rad"], TRUTH.robot.stiffness, rtol=0.01)
    assert cal["damping_ratio"] == pytest.approx(0.03, rel=0.1)
    assert len(cal["records"]) == 8 and cal["records"][0]["record"] == "pose1"
    assert all(0 < p < 1 for p in cal["band"]["stiffness_pct"])
    rf = body["robot_file"]
    assert rf["fingerprint"] == body["fingerprint"] and rf["identification"]["band"]


def _post(client, recs):
    return client.post("/v1/robot/identify", content=json.dumps({"records": recs}),
                       headers=JSON)


@pytest.mark.parametrize("fault, field, message", [
    ("nan", "samples_m_s2", "not finite"),
    ("short", "samples_m_s2", "too short"),
    ("clipped", "samples_m_s2", "clipped"),
    ("no_pose", "pose_rad", "has no pose"),
    ("rate", "sample_rate_hz", "sample-rate mismatch"),
    ("no_mode", "samples_m_s2", "no mode found"),
])
def test_bad_record_is_422_naming_record_and_field(client, records, fault, field, message):
    bad = json.loads(json.dumps(records[2]))
    if fault == "nan":
        bad["samples_m_s2"][3][0] = float("nan")
    elif fault == "short":
        bad["samples_m_s2"] = bad["samples_m_s2"][:200]
    elif fault == "clipped":
        bad["sensor"]["full_scale_m_s2"] = 0.5 * float(np.abs(bad["samples_m_s2"]).max())
    elif fault == "no_pose":
        del bad["pose_rad"]
    elif fault == "rate":
        bad["t_s"] = (np.arange(len(bad["samples_m_s2"])) / 500.0).tolist()
    elif fault == "no_mode":
        bad["samples_m_s2"] = np.random.default_rng(0).normal(size=(2000, 3)).tolist()
    r = _post(client, records[:2] + [bad])
    assert r.status_code == 422, r.text
    err = r.json()["error"]
    assert message in err["message"] and "'pose3'" in err["message"]
    assert err["details"][0]["record"] == "pose3" and err["details"][0]["field"] == field


def test_more_records_or_samples_than_the_budget_is_413(client, records):
    r = _post(client, records + records[:1])
    assert r.status_code == 413 and r.json()["error"]["code"] == "too_large"
    long = json.loads(json.dumps(records[0]))
    long["samples_m_s2"] = long["samples_m_s2"] * 2
    r = _post(client, [long])
    assert r.status_code == 413 and "pose1" in r.json()["error"]["message"]


def test_record_png(client, records):
    r = client.post("/v1/robot/identify/plot.png", json={"record": records[0]})
    assert r.status_code == 200 and r.content.startswith(PNG)
    assert r.headers["content-type"] == "image/png"


def test_openapi_documents_the_record_format(client):
    spec = client.get("/openapi.json").json()
    schemas = spec["components"]["schemas"]
    assert {"RingDownRecordIn", "RecordExcitation", "Identification"} <= set(schemas)
    assert "/v1/robot/identify" in spec["paths"] and "/v1/robot/identify/plot.png" in spec["paths"]


def test_get_robot_shows_builtin_and_fingerprint(client):
    body = client.get("/v1/robot").json()
    assert body["source"] == "builtin:fanuc_m20ia_paper"
    assert body["fingerprint"] == builtin_robot().fingerprint
    assert body["identified_band"] is None and body["damping_ratio"] == 0.02


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory, records):
    """A robot file identified through the CLI, and a coarse map built for it."""
    d = tmp_path_factory.mktemp("cal")
    for r in records:
        (d / f"{r['name']}.json").write_text(json.dumps(r))
    robot_json, map_npz = d / "robot.json", d / "map.npz"
    assert cli.main(["identify", *[str(d / f"pose{i}.json") for i in range(1, 9)],
                     "--out", str(robot_json)]) == 0
    assert cli.main(["map", "build", "--robot", str(robot_json), "--step-deg", "90",
                     "--workers", "1", "--no-progress", "--out", str(map_npz)]) == 0
    return robot_json, map_npz


def test_cli_identify_and_map_build_share_the_fingerprint(calibrated, capsys):
    robot_json, map_npz = calibrated
    rf = read_robot_file(robot_json)
    np.testing.assert_allclose(rf.robot.stiffness, TRUTH.robot.stiffness, rtol=0.01)
    assert map_fingerprint(map_npz) == rf.fingerprint
    assert cli.main(["map", "info", str(map_npz)]) == 0
    assert f"fingerprint: {rf.fingerprint}" in capsys.readouterr().out


def test_service_runs_the_robot_file(calibrated, tmp_path):
    robot_json, map_npz = calibrated
    rf = read_robot_file(robot_json)
    settings = Settings(data_dir=tmp_path, warm_pool=False, robot_file=robot_json,
                        map_file=map_npz)
    with TestClient(create_app(settings)) as c:
        body = c.get("/v1/robot").json()
        assert body["source"] == str(robot_json) and body["fingerprint"] == rf.fingerprint
        np.testing.assert_allclose(body["stiffness_nm_per_rad"], rf.robot.stiffness)
        assert body["damping_ratio"] == rf.damping_ratio
        assert body["identified_band"]["stiffness_pct"] == rf.band["stiffness_pct"]
        # the map loads in a thread and /readyz is 503 until then: under load that outlasts
        # the requests above
        assert c.app.state.service.maps.wait(30)
        assert c.get("/readyz").status_code == 200, c.get("/readyz").text


def test_service_refuses_a_map_of_another_robot_in_one_line(calibrated, tmp_path, monkeypatch,
                                                           capsys):
    robot_json, _ = calibrated
    rf = read_robot_file(robot_json)
    with pytest.raises(RobotMapMismatchError):  # the shipped map is the paper robot's
        create_app(Settings(data_dir=tmp_path, warm_pool=False, robot_file=robot_json))
    monkeypatch.setenv("RIVETPLAN_ROBOT_FILE", str(robot_json))
    monkeypatch.setenv("RIVETPLAN_DATA_DIR", str(tmp_path))
    assert cli.main(["serve"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert rf.fingerprint in err and builtin_robot().fingerprint in err


def test_cli_truth_simulate_plot(tmp_path, capsys):
    truth = tmp_path / "truth.json"
    assert cli.main(["identify", "truth", "--stiffness", "80000", "75000", "82000",
                     "--damping-ratio", "0.025", "--out", str(truth)]) == 0
    out = tmp_path / "recs"
    assert cli.main(["identify", "simulate", "--truth", str(truth), "--out-dir", str(out),
                     "--format", "csv", "--duration-s", "1", "--seed", "3"]) == 0
    files = sorted(out.glob("*.csv"))
    assert len(files) == 8
    assert cli.main(["identify", "plot", str(files[0]), "--robot", str(truth),
                     "--out", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").read_bytes().startswith(PNG)


def test_requests_that_leave_out_zeta_get_the_robots():
    from app.schemas import PoseRequest, with_robot_damping

    left_out = with_robot_damping(PoseRequest(q=[0.0, -0.7, 1.5]), 0.031)
    assert left_out.gun.damping_ratio == 0.031
    given = PoseRequest.model_validate({"q": [0.0, -0.7, 1.5], "gun": {"damping_ratio": 0.02}})
    assert with_robot_damping(given, 0.031).gun.damping_ratio == 0.02
