"""POST /v1/advice/placement and /v1/advice/blow-rate: figures against POST /v1/suitability,
typed errors (422 bad regions and ranges, 413 too many candidates), pictures, OpenAPI, CLI."""

from __future__ import annotations

import json
import math

import pytest

from tests.app.test_api import JSON, error_of, make_client, map_file  # noqa: F401 (fixture)

FACING_X = [0.0, math.pi / 2, 0.0]
PATTERN = {
    "holes": [{"id": f"h{i}{j}", "position": [0.1 * i - 0.1, 0.15 * j - 0.15, 0.0],
               "normal": [0.0, 0.0, 1.0]} for i in range(3) for j in range(3)],
    "frame": {"translation": [0.9, 0.0, 0.0], "rpy": FACING_X},
}
REGION = {"x": [0.5, 0.9], "y": [-0.2, 0.2], "z": [-0.2, 0.2], "yaw": [0.0, 0.0],
          "counts": [5, 3, 3, 1]}


@pytest.fixture(scope="module")
def client(tmp_path_factory, map_file):  # noqa: F811
    with make_client(tmp_path_factory.mktemp("data"), map_file, max_candidates=100) as c:
        c.app.state.service.maps.wait(30)
        yield c


@pytest.fixture(scope="module")
def placement(client):
    r = client.post("/v1/advice/placement", json={**PATTERN, "region": REGION, "n_confirm": 3})
    assert r.status_code == 200, r.text
    return r.json()


def test_ranking_figures_equal_a_direct_suitability_at_the_chosen_frame(client, placement):
    best = placement["best"]
    assert best["confirmed"] and placement["n_candidates"] == 45
    verdicts = client.post("/v1/suitability", json={**PATTERN, "frame": best["frame"]}).json()
    holes = verdicts["holes"]
    counts = {c: sum(h["class"] == c for h in holes)
              for c in ("suitable", "marginal", "unsuitable", "unreachable")}
    assert best["holes_per_class"] == counts
    tips = [h["peak_tip_deflection_m"] for h in holes if h["reachable"]]
    assert best["worst_peak_tip_deflection_m"] == max(tips)
    assert best["mean_peak_tip_deflection_m"] == pytest.approx(sum(tips) / len(tips), rel=1e-12)
    assert best["n_riveted"] == sum(h["reachable"] and h["class"] != "unsuitable" for h in holes)
    assert best["cycle_estimate_s"] == pytest.approx(
        best["blow_time_s"] + best["move_time_s"] + best["settle_time_s"])
    assert best["blow_time_s"] == pytest.approx(best["n_riveted"] * 20 / 30)


def test_the_answer_states_its_rule_and_ranks_by_it(placement):
    assert "every hole must be reachable" in placement["rule"]
    keys = [(c["holes_per_class"]["unreachable"], c["objective"])
            for c in placement["confirmed"]]
    assert keys == sorted(keys)
    assert placement["best"] == placement["confirmed"][0]
    assert placement["current"]["index"] == -1
    assert placement["current"]["frame"] == PATTERN["frame"]


@pytest.mark.parametrize("region, text", [
    ({"x": [0.9, 0.5]}, "x is inverted"),
    ({"counts": [0, 1, 1, 1]}, "x is empty"),
    ({"y": [0.1, 0.1], "counts": [2, 3, 1, 1]}, "y is empty"),
    ({"z": [-20.0, 20.0]}, "z is huge"),
    ({"yaw": [-7.0, 7.0]}, "yaw is huge"),
    ({"counts": [2, 2, 2, 2], "steps": [0.1, 0.1, 0.1, 0.1]}, "counts or steps"),
])
def test_bad_regions_get_422(client, region, text):
    r = client.post("/v1/advice/placement",
                    json={**PATTERN, "region": {**REGION, "counts": [2, 1, 1, 1], **region}})
    err = error_of(r, 422, "invalid_request")
    assert text in err["message"], err


def test_more_candidates_than_the_limit_get_413(client):
    r = client.post("/v1/advice/placement",
                    json={**PATTERN, "region": {**REGION, "counts": [11, 10, 1, 1]}})
    err = error_of(r, 413, "too_large")
    assert err["details"][0]["n_candidates"] == 110 and err["details"][0]["max_candidates"] == 100


def test_placement_png(client):
    r = client.post("/v1/advice/placement?format=png&x_axis=x&y_axis=y",
                    json={**PATTERN, "region": REGION, "n_confirm": 1})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.content[:8] == b"\x89PNG\r\n\x1a\n"
    r = client.post("/v1/advice/placement?format=png&x_axis=x&y_axis=x",
                    json={**PATTERN, "region": REGION, "n_confirm": 1})
    error_of(r, 422, "invalid_request")


def test_blow_rate_sweep_and_png(client):
    body = {**PATTERN, "rates": {"low_hz": 20.0, "high_hz": 40.0, "n_rates": 21}, "n_worst": 2}
    r = client.post("/v1/advice/blow-rate", json=body)
    assert r.status_code == 200, r.text
    a = r.json()
    assert len(a["rates_hz"]) == 21 and len(a["worst_holes"]) == 2
    assert a["best_worst_m"] <= min(a["worst_peak_tip_deflection_m"]) + 1e-15
    assert a["gain_m"] == pytest.approx(a["requested_worst_m"] - a["best_worst_m"])
    verdicts = client.post("/v1/suitability", json=PATTERN).json()["holes"]
    reach = {h["id"]: h for h in verdicts if h["reachable"]}
    assert {h["id"] for h in a["holes"]} == set(reach)
    for h in a["holes"]:  # the requested rate's peaks are the verdicts'
        assert h["peak_tip_deflection_m"] == reach[h["id"]]["peak_tip_deflection_m"]
    r = client.post("/v1/advice/blow-rate?format=png", json=body)
    assert r.status_code == 200 and r.content[:4] == b"\x89PNG"


@pytest.mark.parametrize("rates, text", [
    ({"low_hz": 40.0, "high_hz": 20.0}, "inverted"),
    ({"low_hz": 30.0, "high_hz": 30.0}, "empty"),
    ({"low_hz": 20.0, "high_hz": 40.0, "n_rates": 100000}, "n_rates"),
])
def test_bad_rate_ranges_get_422(client, rates, text):
    r = client.post("/v1/advice/blow-rate", json={**PATTERN, "rates": rates})
    assert text in error_of(r, 422, "invalid_request")["message"]


def test_both_endpoints_are_in_the_openapi_document(client):
    doc = client.get("/openapi.json").json()
    for path, schema in (("/v1/advice/placement", "PlacementAdvice"),
                         ("/v1/advice/blow-rate", "BlowRateAdvice")):
        op = doc["paths"][path]["post"]
        ok = op["responses"]["200"]["content"]
        assert ok["application/json"]["schema"]["$ref"].endswith(schema)
        assert "image/png" in ok
        for status in ("413", "422"):
            assert op["responses"][status]["content"]["application/json"]["schema"][
                "$ref"].endswith("/Error")
    assert "warnings" in doc["components"]["schemas"]["Summary"]["properties"]


def test_cli_advise(tmp_path, capsys):
    from app.cli import main

    path = tmp_path / "p.json"
    path.write_text(json.dumps(PATTERN))
    png = tmp_path / "rate.png"
    assert main(["advise", "blow-rate", str(path), "--n-rates", "5", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "best" in out and "resonance margin" in out and png.read_bytes()[:4] == b"\x89PNG"
    assert main(["advise", "placement", str(path), "--x", "0.6", "0.8", "--y", "0", "0",
                 "--z", "0", "0", "--yaw-deg", "0", "0", "--counts", "3", "1", "1", "1",
                 "--confirm", "1", "--out", str(tmp_path / "a.json")]) == 0
    out = capsys.readouterr().out
    assert "3 candidate frames x 9 holes" in out and "rule:" in out
    assert json.loads((tmp_path / "a.json").read_text())["n_candidates"] == 3
    assert main(["advise", "placement", str(path), "--x", "0.8", "0.6"]) == 2
    assert "x is inverted" in capsys.readouterr().err
