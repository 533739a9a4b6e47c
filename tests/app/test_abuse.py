"""Issue 14 over real HTTP: `rivetplan serve` in its own session, watched by an RSS watchdog
(bench/abuse.py's) that SIGKILLs the whole group past 2 GB, so a regression fails here instead
of taking the machine down.

- every attack of the issue gets its 4xx (or completes within budget), with the error shape,
  and the next small plan succeeds at once; the group's peak RSS stays under 2 GB;
- after a 503 timeout the next small plan succeeds within 2 s;
- a seeded Hypothesis fuzz of the plan request (2000 cases: extreme floats, tiny and huge
  limits, gun values) never gets a 5xx, and the server stays healthy after every case;
- /healthz stays fast while clients POST plans;
- kill -9 of the server leaves no process behind 5 s later.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from pathlib import Path

import httpx
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("rivetplan_bench_abuse",
                                               ROOT / "bench" / "abuse.py")
abuse = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = abuse  # dataclasses look their module up there
_spec.loader.exec_module(abuse)

RSS_LIMIT = 2 << 30
FUZZ_CASES = int(os.environ.get("RIVETPLAN_FUZZ_CASES", "2000"))  # the issue asks >= 2000
FAST = [c for c in abuse.cases() if c.setup is None]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = abuse.ServerGroup(tmp_path_factory.mktemp("abuse"), rss_limit=RSS_LIMIT,
                            env={"RIVETPLAN_WARM_POOL": "true",
                                 "RIVETPLAN_MAX_DOWNLOAD_SAMPLES": "150000"})
    srv.start()
    yield srv
    srv.stop()
    assert not srv.watchdog.fired, f"the watchdog killed the server at {RSS_LIMIT} B"


@pytest.fixture(scope="module")
def client(server):
    with httpx.Client(base_url=server.url, timeout=60) as c:
        yield c


def _error_shape(r: httpx.Response) -> dict:
    body = r.json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message", "details"}
    assert body["error"]["message"]
    return body["error"]


@pytest.mark.parametrize("case", FAST, ids=[c.name for c in FAST])
def test_every_attack_is_refused_and_the_server_stays_up(server, client, case):
    out = abuse.run_case(server, client, case, {})
    assert out.ok, out
    assert out.peak_rss_mb < RSS_LIMIT / 2**20
    assert out.next_plan_s < 2.0, out


def test_gun_blows_times_frequency_names_the_estimate_and_the_setting(client):
    r = client.post("/v1/plans", json={"holes": [abuse.HOLE],
                                       "gun": {"frequency_hz": 0.5, "blows": 10000}})
    assert r.status_code == 413
    err = _error_shape(r)
    assert err["code"] == "too_large"
    d = err["details"][0]
    assert d["estimate"] == "samples_per_rivet" and d["setting"] == \
        "RIVETPLAN_MAX_SAMPLES_PER_RIVET" and d["value"] > d["limit"]
    r = client.post("/v1/suitability", json={"holes": [abuse.HOLE],
                                             "gun": {"frequency_hz": 0.1, "blows": 10000}})
    assert r.status_code == 422 and "frequency_hz" in _error_shape(r)["message"]


@pytest.mark.exclusive
def test_a_long_download_streams_and_its_duration_times_rate_is_bounded(server, client):
    body = {**abuse.small_plan(3), "gun": {"frequency_hz": 2.0, "blows": 300}}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 201, r.text
    plan = r.json()
    duration = plan["summary"]["cycle_time_s"]
    assert duration > 450
    url = f"/v1/plans/{plan['id']}/trajectory"
    over = client.get(url, params={"format": "csv", "rate_hz": 1000})  # > 150,000 rows
    assert over.status_code == 413
    assert _error_shape(over)["details"][0]["setting"] == "RIVETPLAN_MAX_DOWNLOAD_SAMPLES"
    server.watchdog.reset_window()
    t0 = time.perf_counter()
    with client.stream("GET", url, params={"format": "csv",
                                           "rate_hz": 150_000 / duration * 0.99}) as resp:
        assert resp.status_code == 200
        first = None
        rows = 0
        for chunk in resp.iter_bytes():
            first = first or time.perf_counter() - t0
            rows += chunk.count(b"\n")
    assert first < 2.0
    assert rows > 145_000
    assert server.watchdog.window_peak < RSS_LIMIT


def test_downloads_beyond_the_bound_get_429(server, client):
    r = client.post("/v1/plans", json={**abuse.small_plan(3),
                                       "gun": {"frequency_hz": 2.0, "blows": 100}})
    url = f"/v1/plans/{r.json()['id']}/trajectory"
    streams = [client.stream("GET", url, params={"format": "json", "rate_hz": 500})
               for _ in range(2)]  # RIVETPLAN_MAX_DOWNLOADS = 2
    opened = [s.__enter__() for s in streams]
    try:
        readers = []  # held: a dropped iter_raw closes its connection, and frees its slot
        for resp in opened:
            assert resp.status_code == 200
            readers.append(resp.iter_raw(1024))
            next(readers[-1])  # streaming now
        third = client.get(url, params={"format": "csv", "rate_hz": 10})
        assert third.status_code == 429
        assert _error_shape(third)["code"] == "busy"
    finally:
        for s in streams:
            s.__exit__(None, None, None)
    end = time.monotonic() + 5
    while time.monotonic() < end:  # the slots free once the streams are closed
        if client.get(url, params={"format": "csv", "rate_hz": 10}).status_code == 200:
            break
        time.sleep(0.1)
    else:
        pytest.fail("the download slots were not given back")


@pytest.mark.exclusive
def test_after_a_timeout_the_next_small_plan_succeeds_within_2_s(client):
    body = {**abuse.small_plan(120, "ocp"), "options": {"timing": "ocp", "time_limit_s": 0.3}}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 503 and _error_shape(r)["code"] == "timeout"
    t0 = time.perf_counter()
    r = client.post("/v1/plans", json=abuse.small_plan(2))
    assert r.status_code == 201, r.text
    assert time.perf_counter() - t0 < 2.0


@pytest.mark.exclusive
def test_healthz_stays_fast_while_clients_post_plans(server):
    """40 clients for 6 s (CI's two shared cores; bench/abuse.py runs 100 for 60 s)."""
    load = abuse.health_load(server.url, clients=40, seconds=6.0)
    assert load["/healthz"]["n"] > 20
    assert load["/healthz"]["p99_ms"] < 250, load
    assert load["/readyz"]["p99_ms"] < 250, load
    assert server.alive()


# -- the fuzz --------------------------------------------------------------------------------
EXTREME = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e-9, 1e-6, 1e-3, 0.05, 1.0, 30.0, 1e3, 1e6,
                     1e9, 1e300, 1.7976931348623157e308, -1.0, -1e308]),
)
POSITIVE = st.one_of(EXTREME, st.floats(min_value=1e-12, max_value=1e12))


@st.composite
def plan_requests(draw) -> dict:
    n = draw(st.integers(1, 3))
    holes = [{"id": draw(st.text(max_size=5)) + str(i),
              "position": [draw(st.one_of(st.floats(0.3, 0.8), EXTREME)),
                           draw(st.floats(-0.3, 0.3)), draw(st.floats(0.0, 0.5))]}
             for i in range(n)]
    body: dict = {"holes": holes}
    if draw(st.booleans()):
        body["gun"] = {k: draw(POSITIVE) for k in draw(st.sets(st.sampled_from(
            ["force_n", "frequency_hz", "pulse_width_s", "damping_ratio"])))}
        if draw(st.booleans()):
            body["gun"]["blows"] = draw(st.one_of(st.integers(-5, 20_000),
                                                  st.sampled_from([1, 10_000, 2**63])))
    if draw(st.booleans()):
        body["limits"] = {k: [draw(POSITIVE)] * 3 for k in draw(st.sets(st.sampled_from(
            ["velocity", "acceleration", "jerk", "torque"]), min_size=1))}
    body["options"] = {"timing": draw(st.sampled_from(["ruckig", "toppra", "ocp"])),
                       "time_limit_s": draw(st.sampled_from([0.2, 0.5])),
                       "ordering": "as_given"}
    if draw(st.booleans()):
        body["options"][draw(st.sampled_from(["settle_tolerance_m", "vibration_weight",
                                              "max_tip_deflection_m"]))] = draw(EXTREME)
    return body


def test_fuzz_the_plan_request_no_5xx_bounded_rss_healthy(server, client):
    seen: dict[int, int] = {}

    @seed(14)
    @settings(max_examples=FUZZ_CASES, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(body=plan_requests(), path=st.sampled_from(["/v1/plans", "/v1/plans",
                                                       "/v1/suitability"]))
    def case(body, path):
        if path == "/v1/suitability":
            body = {k: v for k, v in body.items() if k in ("holes", "frame", "gun")}
        r = client.post(path, json=body)
        seen[r.status_code] = seen.get(r.status_code, 0) + 1
        assert r.status_code < 500 or r.json()["error"]["code"] == "timeout", \
            (body, r.status_code, r.text[:500])
        if r.status_code >= 400:
            _error_shape(r)
        assert not server.watchdog.fired and server.alive(), server.log_tail()
        assert server.watchdog.peak < RSS_LIMIT
        assert client.get("/healthz", timeout=5).status_code == 200

    case()
    print("fuzz statuses:", dict(sorted(seen.items())))
    assert sum(seen.values()) >= FUZZ_CASES
    assert seen.get(201, 0) > 0 and seen.get(422, 0) > 0, seen


def _session_pids(sid: int) -> list[int]:
    pids = []
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/stat", "rb") as fh:
                    fields = fh.read().rsplit(b")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != b"Z":
                pids.append(int(entry.name))
    return pids


def test_the_watchdog_kills_a_group_past_its_limit(tmp_path):
    """The watchdog itself: a process that grows past a small limit is killed, not waited on."""
    import subprocess

    proc = subprocess.Popen([sys.executable, "-c", "import time; b = bytearray(300 << 20); "
                             "b[::4096] = b'x' * len(b[::4096]); time.sleep(30)"],
                            start_new_session=True)
    dog = abuse.Watchdog(proc.pid, limit=100 << 20)
    dog.start()
    try:
        assert proc.wait(timeout=20) == -9
        assert dog.fired and dog.peak > 100 << 20
    finally:
        dog.stop()
        if proc.poll() is None:
            proc.kill()


def test_kill_9_leaves_no_process_behind(server, client):
    """Last in this module: it ends the module's server."""
    srv = server
    try:
        r = client.post("/v1/plans", json=abuse.small_plan(60))  # 60 legs: the worker pool
        assert r.status_code == 201, r.text
        sid = srv.proc.pid
        before = _session_pids(sid)
        n_workers = os.cpu_count() or 1
        # server, fork server, resource tracker, workers
        assert len(before) >= 3 + min(n_workers, 8), before
        os.kill(srv.proc.pid, 9)  # the server only, as the OOM killer or a crash would
        srv.proc.wait(timeout=10)
        time.sleep(5)
        left = _session_pids(sid)
        assert left == [], f"{len(left)} processes left 5 s after kill -9: {left}"
    finally:
        srv.kill()
