"""app.store: plans survive a new Store on the same database, writes are whole, the trajectory
comes back as the very same PlanTrajectory (bit-identical samples at any rate).

Every test that takes `store_url` runs twice: on a SQLite file and on a real PostgreSQL server
(tests/app/pg.py)."""

from __future__ import annotations

import json
import math
import sqlite3
import zlib
from dataclasses import replace
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from app.store import Store, decode_trajectory, encode_trajectory, sqlite_file
from dynamics.impact import Gun
from dynamics.robot import paper_robot
from planner.motion.move import residual_of
from planner.motion.request import MoveRequest
from planner.motion.toppra_backend import ToppraBackend
from planner.trajectory import DwellSegment, MoveSegment, PlanTrajectory, dwell_target

ROBOT = paper_robot()
REQUEST = {"holes": [{"id": "a", "position": [0.8, 0.0, 0.0], "normal": None}],
           "options": {"time_limit_s": 60.0}}
RESULT = {"order": ["a"], "holes": [], "rejected": [], "summary": {"n_holes": 1}}


@pytest.fixture(scope="module")
def plan_trajectory() -> PlanTrajectory:
    """home -> q1, rivet at q1, q1 -> home: two toppra moves and one dwell."""
    q0 = ROBOT.home
    q1 = np.array([0.3, -0.2, 1.1])
    gun = Gun(direction=[1.0, 0.0, 0.0])
    backend = ToppraBackend()
    m1 = backend.plan(MoveRequest(ROBOT, q0, q1))
    m2 = backend.plan(MoveRequest(ROBOT, q1, q0))
    tm1 = dwell_target(ROBOT, q1)
    d = DwellSegment(t0=m1.duration, hole=0, q=q1, e=np.array([1.0, 0.0, 0.0]), gun=gun,
                     settle_s=0.05, target=tm1)
    segs = (MoveSegment(0.0, m1, tm1), d,
            MoveSegment(d.t0 + d.duration, m2, dwell_target(ROBOT, q0)))
    return PlanTrajectory(robot=ROBOT, segments=segs, zeta=gun.damping_ratio)


@pytest.mark.parametrize("rate_hz", [10.0, 250.0, 333.0, 1000.0])
def test_stored_trajectory_samples_exactly_like_the_planned_one(plan_trajectory, rate_hz):
    back = decode_trajectory(encode_trajectory(plan_trajectory, ROBOT.limits))
    assert back.duration == plan_trajectory.duration
    a, b = plan_trajectory.sample(rate_hz), back.sample(rate_hz)
    np.testing.assert_array_equal(a.t, b.t)
    for name in a.CHANNELS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert list(a.phase) == list(b.phase) and list(a.hole) == list(b.hole)
    np.testing.assert_array_equal(back.breakpoints, plan_trajectory.breakpoints)


def test_the_blob_is_strict_json_and_non_finite_numbers_read_back_as_they_were(
        plan_trajectory):
    """orjson writes NaN and inf as null, which would read back as something else (a move
    option of math.inf, "no bound", would not even decode): a trajectory with a non-finite
    number is written by the json module instead and reads back the same; any other is
    strict JSON."""
    blob = encode_trajectory(plan_trajectory, ROBOT.limits)
    json.loads(zlib.decompress(blob), parse_constant=lambda c: pytest.fail(f"wrote {c}"))
    seg = plan_trajectory.segments[0]
    jerk = seg.move.profile.jerk.copy()
    jerk[1, 2] = np.nan
    req = replace(seg.move.request,
                  options=replace(seg.move.request.options, residual_fraction=math.inf))
    odd = replace(seg.move, request=req, profile=replace(seg.move.profile, jerk=jerk))
    traj = replace(plan_trajectory, segments=(replace(seg, move=odd),
                                              *plan_trajectory.segments[1:]))
    back = decode_trajectory(encode_trajectory(traj, ROBOT.limits)).segments[0].move
    assert back.request.options.residual_fraction == math.inf
    np.testing.assert_array_equal(back.profile.jerk, jerk)  # NaN where it was
    np.testing.assert_array_equal(back.profile.q, seg.move.profile.q)


def test_a_blob_the_json_module_wrote_with_a_nan_still_decodes(plan_trajectory):
    """Blobs stored before orjson were written by the json module, which writes NaN: orjson
    refuses that text, so decoding falls back to the json module for them."""
    doc = json.loads(zlib.decompress(encode_trajectory(plan_trajectory, ROBOT.limits)))
    doc["segments"][0]["solve_time_s"] = float("nan")
    back = decode_trajectory(zlib.compress(json.dumps(doc).encode()))
    assert np.isnan(back.segments[0].move.solve_time_s)
    assert back.duration == plan_trajectory.duration


def test_stored_moves_keep_their_arrival_and_old_blobs_integrate_it_again(plan_trajectory,
                                                                          monkeypatch):
    """The arrival under the model of record is stored with each move: decoding gives the
    planned Arrival itself, without integrating the move again. A plan stored before that
    (no arrival keys) decodes to the same numbers, integrated again."""
    blob = encode_trajectory(plan_trajectory, ROBOT.limits)
    doc = json.loads(zlib.decompress(blob))
    for seg in doc["segments"]:
        seg.pop("arrival_state", None)
        seg.pop("arrival_transition", None)
    old = zlib.compress(json.dumps(doc).encode())
    planned = [s.move for s in plan_trajectory.segments if isinstance(s, MoveSegment)]
    decoded_old = decode_trajectory(old)
    with monkeypatch.context() as m:  # a blob with the arrivals never integrates a move
        m.setattr("app.store.residual_of", lambda *a: pytest.fail("integrated again"))
        decoded = decode_trajectory(blob)
    for back in (decoded, decoded_old):
        moves = [s.move for s in back.segments if isinstance(s, MoveSegment)]
        assert len(moves) == len(planned) == 2
        for got, want in zip(moves, planned, strict=True):
            again = residual_of(want.request, want.profile)  # what decoding computed before
            for field in ("state", "transition", "eta", "eta_dot", "energy", "tip_amplitude",
                          "tip_deflection", "amplitudes"):
                np.testing.assert_array_equal(getattr(got.residual, field),
                                              getattr(again, field), err_msg=field)
            np.testing.assert_array_equal(got.residual.state, want.residual.state)


def test_a_sqlite_uri_filename_is_its_path_not_a_folder_named_file(tmp_path, monkeypatch):
    """`sqlite:///file:PATH?mode=rwc&uri=true` (SQLAlchemy's URI filenames) names PATH: its
    folder is made there, the free-space check looks there, and no folder "file:" appears
    where the server runs (the read-only store test had left one in the checkout)."""
    monkeypatch.chdir(tmp_path)
    db = tmp_path / "data" / "plans.sqlite3"
    url = f"sqlite:///file:{db}?mode=rwc&uri=true"
    assert sqlite_file(url) == db
    assert sqlite_file(f"sqlite:///{db}") == db
    assert sqlite_file("sqlite://") is None
    assert sqlite_file("sqlite:///file:mem?mode=memory&uri=true") is None
    assert sqlite_file("postgresql+psycopg://u@h/db") is None
    store = Store(url)
    store.add_done("p1", datetime.now(UTC), REQUEST, 1, 60.0, RESULT, b"x")
    assert store.get("p1") is not None and db.is_file()
    assert not (tmp_path / "file:").exists()
    assert store._file == db
    store.close()


def test_stored_trajectory_is_smaller_than_its_samples(plan_trajectory):
    data = encode_trajectory(plan_trajectory, ROBOT.limits)
    samples = plan_trajectory.sample(1000.0)
    sampled = sum(getattr(samples, c).nbytes for c in ("t", *samples.CHANNELS))
    assert len(data) < sampled / 4  # the segments, not every 1 kHz sample


def test_a_plan_survives_a_new_store_on_the_same_database(store_url, plan_trajectory):
    url = store_url
    created = datetime.now(UTC)
    blob = encode_trajectory(plan_trajectory, ROBOT.limits)
    store = Store(url)
    store.add_done("p1", created, REQUEST, 1, 60.0, RESULT, blob)
    store.close()
    again = Store(url)
    rec = again.get("p1")
    assert rec is not None and rec.status == "done" and rec.progress == 1.0
    assert rec.request == REQUEST and rec.result == RESULT and rec.summary == RESULT["summary"]
    assert abs((rec.created - created).total_seconds()) < 1e-3
    assert again.trajectory("p1") == blob
    assert again.get("nope") is None


def test_a_store_opens_when_another_server_creates_its_tables_at_the_same_moment(
        tmp_path, monkeypatch):
    """Two servers starting on one new PostgreSQL database: the later CREATE TABLE fails with
    a unique violation in pg_type (an IntegrityError; seen in CI). The store then finds the
    tables the other made instead of refusing to start."""
    from sqlalchemy import exc

    import app.store as store_module

    real = store_module.Base.metadata.create_all
    calls = []

    def racing(engine, *args, **kwargs):
        calls.append(engine)
        real(engine, *args, **kwargs)  # the other server's tables, then our CREATE fails
        if len(calls) == 1:
            raise exc.IntegrityError("CREATE TABLE plans", {}, Exception(
                'duplicate key value violates unique constraint "pg_type_typname_nsp_index"'))

    monkeypatch.setattr(store_module.Base.metadata, "create_all", racing)
    store = Store(f"sqlite:///{tmp_path / 'plans.sqlite3'}")
    store.add_done("p1", datetime.now(UTC), REQUEST, 1, 60.0, RESULT, b"x")
    assert store.get("p1").status == "done" and len(calls) == 2
    store.close()


def test_sqlite_runs_in_wal_mode(tmp_path):
    path = tmp_path / "plans.sqlite3"
    store = Store(f"sqlite:///{path}")
    with store.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
    store.close()
    assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_background_lifecycle_and_listing_newest_first(store_url):
    store = Store(store_url)
    t0 = datetime.now(UTC)
    store.add_running("old", t0, REQUEST, 1, 60.0)
    store.add_running("new", t0 + timedelta(seconds=1), REQUEST, 1, 60.0)
    store.set_progress("old", 0.4)
    assert store.get("old").progress == 0.4 and store.get("old").result is None
    assert store.trajectory("old") is None
    store.finish("old", RESULT, b"x")
    store.fail("new", {"code": "timeout", "message": "late", "details": []})
    store.set_progress("new", 0.9)  # a failed plan's progress no longer moves
    assert store.get("old").status == "done" and store.trajectory("old") == b"x"
    assert store.get("new").status == "failed" and store.get("new").error["code"] == "timeout"
    assert store.get("new").progress == 0.0
    assert [p["id"] for p in store.list()] == ["new", "old"]
    assert [p["id"] for p in store.list(limit=1, offset=1)] == ["old"]
    assert store.list()[1]["summary"] == RESULT["summary"]


def test_running_plans_past_their_limit_are_failed_as_stale(store_url):
    store = Store(store_url)
    now = datetime.now(UTC)
    store.add_running("dead", now - timedelta(seconds=200), REQUEST, 1, 60.0)
    store.add_running("alive", now - timedelta(seconds=10), REQUEST, 1, 60.0)
    err = {"code": "interrupted", "message": "gone", "details": []}
    assert store.fail_stale(err, now) == 1
    assert store.get("dead").status == "failed" and store.get("dead").error == err
    assert store.get("alive").status == "running"
