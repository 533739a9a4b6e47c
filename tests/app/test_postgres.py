"""The service on a real PostgreSQL server (tests/app/pg.py), as README's
RIVETPLAN_DATABASE_URL sets it up: two server processes write plans to one database at the
same time, a restart keeps every plan byte for byte, and a server killed with SIGKILL in the
middle of a plan leaves the plan running-then-failed, never half written. (The store's own
tests run against PostgreSQL too: test_store.py's `store_url`.)"""

from __future__ import annotations

import json
import re
import threading
from datetime import datetime
from pathlib import Path

import httpx
import pytest

from app.store import Store
from dynamics.vibration_map import MapGrid, build_map
from tests.app.live import Server
from tests.app.pg import PORT

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def pattern(first: int, n: int, **options) -> dict:
    body = json.loads((EXAMPLES / "curved_panel.json").read_text())
    body["holes"] = body["holes"][first:first + n]
    body["options"] = {"timing": "toppra", **options}
    return body


@pytest.fixture(scope="module")
def map_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("map") / "map30.npz"
    build_map(grid=MapGrid.from_step_deg(30.0), workers=1).save(path)
    return path


@pytest.fixture(scope="module")
def database(postgres):
    return postgres.new_database()


@pytest.fixture(scope="module")
def servers(tmp_path_factory, map_file, database):
    """Two server processes on one database, started at the same time (both create the
    schema: the second must cope with the first)."""
    pair = [Server(tmp_path_factory.mktemp("data"), map_file, database_url=database,
                   warm_pool="false") for _ in range(2)]
    starts = [threading.Thread(target=s.start) for s in pair]
    for t in starts:
        t.start()
    for t in starts:
        t.join()
    assert all(s.proc is not None for s in pair), "a server did not start"
    yield pair
    for s in pair:
        s.stop()


def downloads(url: str, plan_id: str) -> dict[str, bytes]:
    with httpx.Client(base_url=url, timeout=60) as c:
        return {fmt: c.get(f"/v1/plans/{plan_id}/trajectory",
                           params={"format": fmt, "rate_hz": 40}).content
                for fmt in ("json", "csv", "joint_trajectory")}


def test_two_servers_write_one_database_at_once_and_survive_a_restart(servers, database):
    results: list[tuple[int, dict]] = []
    lock = threading.Lock()

    def client(k: int) -> None:
        srv = servers[k % 2]
        with httpx.Client(base_url=srv.url, timeout=120) as c:
            r = c.post("/v1/plans", json=pattern(3 * k, 3))
            with lock:
                results.append((r.status_code, r.json()))

    threads = [threading.Thread(target=client, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [status for status, _ in results] == [201] * 6, results
    plans = {body["id"]: body for _, body in results}
    assert len(plans) == 6
    for srv in servers:  # each server reads what both wrote
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            listed = [p["id"] for p in c.get("/v1/plans").json()["plans"]]
            assert set(plans) <= set(listed)
            for pid, body in plans.items():
                assert c.get(f"/v1/plans/{pid}").json() == body
    some = next(iter(plans))
    before = downloads(servers[0].url, some)
    assert before == downloads(servers[1].url, some)
    assert before["csv"].startswith(b"t,q1,q2,q3")

    servers[0].stop()
    servers[0].start()
    with httpx.Client(base_url=servers[0].url, timeout=60) as c:
        for pid, body in plans.items():
            assert c.get(f"/v1/plans/{pid}").json() == body
    assert downloads(servers[0].url, some) == before
    store = Store(database)
    try:
        assert {r["id"] for r in store.list(limit=100)} >= set(plans)
    finally:
        store.close()


def test_a_server_killed_mid_plan_leaves_no_half_plan(servers, database):
    srv = servers[1]
    with httpx.Client(base_url=srv.url, timeout=60) as c:
        done = c.post("/v1/plans", json=pattern(40, 3)).json()
        r = c.post("/v1/plans", json=pattern(0, 40, wait=False, timing="ocp"))
        assert r.status_code == 202, r.text
        running = r.json()
        assert c.get(f"/v1/plans/{running['id']}").json()["status"] == "running"
    srv.kill()  # SIGKILL while the plan runs: no shutdown hook marks it failed
    srv.start()
    # the new server fails the dead process's plan at start-up (issue 14), with nothing of
    # a half-computed result stored; the finished plan is untouched
    with httpx.Client(base_url=srv.url, timeout=60) as c:
        after = c.get(f"/v1/plans/{running['id']}").json()
        assert after["status"] == "failed" and after["error"]["code"] == "interrupted"
        assert after["summary"] is None and after["order"] == [] and after["holes"] == []
        r = c.get(f"/v1/plans/{running['id']}/trajectory")
        assert r.status_code == 409 and r.json()["error"]["code"] == "not_done"
        assert c.get(f"/v1/plans/{done['id']}").json() == done


def test_the_readmes_database_url_works(postgres):
    """README's RIVETPLAN_DATABASE_URL, with the test server's socket folder and a database
    of its own: the settings accept it and a store on it keeps a plan."""
    from app.config import Settings

    readme = (ROOT / "README.md").read_text()
    url = re.search(r"RIVETPLAN_DATABASE_URL='(postgresql\+psycopg://[^']+)'", readme).group(1)
    assert url == "postgresql+psycopg://rivetplan@/rivetplan?host=/var/run/postgresql"
    db = postgres.new_database().split("/")[3].split("?")[0]
    ours = url.replace("/rivetplan?", f"/{db}?").replace(
        "host=/var/run/postgresql", f"host={postgres.socket_dir}&port={PORT}")
    store = Store(Settings(database_url=ours).resolved_database_url())
    try:
        store.add_running("p", datetime.now().astimezone(), {"holes": []}, 1, 60.0)
        assert store.get("p").status == "running"
        assert store.engine.dialect.name == "postgresql"
    finally:
        store.close()
