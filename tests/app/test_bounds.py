"""Issue 14 in process (TestClient): typed store errors (disk full, read-only, low space),
/readyz 503 store_unavailable, interrupted plans failed at start-up, offline docs, one-line
start-up errors, and the bounds of the request schema."""

from __future__ import annotations

import os
import subprocess
import sys
from datetime import UTC, datetime

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event
from sqlalchemy.orm import sessionmaker

from app.config import Settings
from app.main import create_app
from app.store import Store, check_storable, make_engine
from dynamics.errors import InvalidParameterError

HOLES = [{"id": "a", "position": [0.5, 0.0, 0.3]}, {"id": "b", "position": [0.6, 0.1, 0.3]}]
PLAN = {"holes": HOLES, "options": {"timing": "ruckig"}}
REQUEST = {"holes": [{"id": "x", "position": [0.5, 0, 0.3], "normal": None}],
           "options": {"time_limit_s": 60.0}}


def client_for(tmp_path, **overrides) -> TestClient:
    settings = Settings(data_dir=tmp_path, **{"warm_pool": False, **overrides})
    return TestClient(create_app(settings), raise_server_exceptions=False)


def error_of(r, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message", "details"}
    assert body["error"]["code"] == code
    return body["error"]


def test_a_full_disk_fails_the_plan_with_507_and_readyz_says_so(tmp_path):
    with client_for(tmp_path) as c:
        c.app.state.service.maps.wait(30)
        assert c.post("/v1/plans", json=PLAN).status_code == 201

        @event.listens_for(c.app.state.service.store.engine, "connect")
        def _tiny(dbapi_connection, _record):  # SQLite's own SQLITE_FULL, as on a full disk
            dbapi_connection.execute("PRAGMA max_page_count = 1")

        c.app.state.service.store.engine.dispose()  # new connections get the cap
        err = error_of(c.post("/v1/plans", json=PLAN), 507, "insufficient_storage")
        assert "full" in err["message"]
        error_of(c.get("/readyz"), 503, "store_unavailable")
        listed = c.get("/v1/plans").json()["plans"]
        assert len(listed) == 1  # the failed one was never half stored


def test_a_read_only_store_is_503_store_unavailable(tmp_path):
    with client_for(tmp_path) as c:
        c.app.state.service.maps.wait(30)
        store = c.app.state.service.store
        assert c.get("/readyz").status_code == 200
        db = store.engine.url.database
        store.engine = make_engine(f"sqlite:///file:{db}?mode=ro&uri=true")
        store._session = sessionmaker(store.engine, expire_on_commit=False)
        err = error_of(c.post("/v1/plans", json=PLAN), 503, "store_unavailable")
        assert "read-only" in err["message"]
        error_of(c.get("/readyz"), 503, "store_unavailable")
        background = {**PLAN, "options": {"timing": "ruckig", "wait": False}}
        error_of(c.post("/v1/plans", json=background), 503, "store_unavailable")


def test_low_free_space_makes_readyz_503_and_refuses_plans_before_work(tmp_path):
    with client_for(tmp_path, min_free_bytes=2**62) as c:
        c.app.state.service.maps.wait(30)
        err = error_of(c.get("/readyz"), 503, "store_unavailable")
        assert "RIVETPLAN_MIN_FREE_BYTES" in err["message"]
        error_of(c.post("/v1/plans", json=PLAN), 507, "insufficient_storage")


def test_plans_of_a_dead_server_are_failed_interrupted_at_start_up(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'rivetplan.sqlite3'}")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    store.add_running("p1", datetime.now(UTC), REQUEST, 1, 60.0)
    with store._tx("test") as s:  # as a server that has since died wrote it
        s.execute(store_update().values(owner=f"{os.uname().nodename}:{dead}:1"))
    store.close()
    with client_for(tmp_path) as c:
        plan = c.get("/v1/plans/p1").json()
        assert plan["status"] == "failed" and plan["error"]["code"] == "interrupted"


def store_update():
    from sqlalchemy import update

    from app.store import PlanRow

    return update(PlanRow).where(PlanRow.id == "p1")


def test_docs_and_redoc_serve_their_assets_from_the_package(tmp_path):
    with client_for(tmp_path) as c:
        for page, asset in (("/docs", "swagger-ui-bundle.js"), ("/redoc",
                                                                 "redoc.standalone.js")):
            html = c.get(page).text
            assert "cdn." not in html and "https://" not in html.replace(
                "https://fastapi", "")  # no asset from another host
            assert f"/static-offline-docs/{asset}" in html
            js = c.get(f"/static-offline-docs/{asset}")
            assert js.status_code == 200 and len(js.content) > 100_000


def test_strings_must_be_unicode_scalar_values_and_nothing_unstorable_is_stored():
    with pytest.raises(InvalidParameterError, match="cannot be stored"):
        check_storable({"holes": [{"id": "\ud800"}]}, "request")
    with pytest.raises(InvalidParameterError, match="cannot be stored"):
        check_storable({"summary": {"x": float("nan")}}, "result")
    check_storable({"id": "é✓"}, "request")
    from pydantic import ValidationError

    from app.schemas import Hole

    with pytest.raises(ValidationError, match="unicode"):
        Hole.model_validate({"id": "\ud800", "position": [0.5, 0, 0.3]})


@pytest.mark.parametrize("body, field", [
    ({"gun": {"frequency_hz": 0.1}}, "gun.frequency_hz"),
    ({"gun": {"blows": 20000}}, "gun.blows"),
    ({"gun": {"pulse_width_s": 1e-9}}, "gun.pulse_width_s"),
    ({"limits": {"velocity": [1e308] * 3}}, "limits.velocity[0]"),
    ({"limits": {"jerk": [0.0] * 3}}, "limits.jerk[0]"),
    ({"options": {"settle_tolerance_m": 1e-300}}, "options.settle_tolerance_m"),
    ({"start_q": [1e300, 0, 0]}, "start_q[0]"),
])
def test_schema_bounds_name_the_field(tmp_path, body, field):
    with client_for(tmp_path) as c:
        err = error_of(c.post("/v1/plans", json={"holes": HOLES, **body}), 422,
                       "invalid_request")
        assert err["details"][0]["field"] == field


def test_offset_is_bounded(tmp_path):
    with client_for(tmp_path) as c:
        err = error_of(c.get("/v1/plans", params={"offset": 2**63}), 422, "invalid_request")
        assert err["details"][0]["field"] == "offset"
        assert c.get("/v1/plans", params={"offset": 10**9}).status_code == 200


@pytest.mark.parametrize("env, needle", [
    ({"RIVETPLAN_DATA_DIR": "{tmp}/file/sub"}, "RIVETPLAN_DATA_DIR={tmp}/file/sub: cannot "
                                               "create the directory"),
    ({"RIVETPLAN_DATABASE_URL": "sqlite:///file:{tmp}/ro.db?mode=ro&uri=true"},
     "cannot open the plan store for writing (attempt to write a readonly database)"),
    ({"RIVETPLAN_MAP_FILE": "{tmp}/none.npz"}, "RIVETPLAN_MAP_FILE={tmp}/none.npz: no such"),
    ({"RIVETPLAN_MAX_HOLES": "many"}, "RIVETPLAN_MAX_HOLES='many'"),
])
def test_start_up_errors_are_one_line_naming_the_setting_and_path(tmp_path, env, needle):
    (tmp_path / "file").write_text("a file, not a directory")
    Store(f"sqlite:///{tmp_path / 'ro.db'}").close()
    full = {**os.environ, "RIVETPLAN_DATA_DIR": str(tmp_path / "data"),
            **{k: v.format(tmp=tmp_path) for k, v in env.items()}}
    r = subprocess.run([sys.executable, "-m", "app.cli", "serve", "--port", "9"], env=full,
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rivetplan: error: "), r.stderr
    assert needle.format(tmp=tmp_path) in lines[0]
