"""planner.export: the three download formats round-trip the Trajectory value exactly, carry
the gun's events, and the ROS form has a header, the chosen joint names and the chosen effort."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from planner import export as formats
from planner.trajectory import Trajectory


def synthetic(n: int, seed: int = 0, rate_hz: float = 250.0) -> Trajectory:
    """A Trajectory with awkward floats (tiny, huge, negative zero, many digits)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    ch = {name: rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-12, 6, size=(n, 3))
          for name in Trajectory.CHANNELS}
    ch["q"][0] = [-0.0, 1e-300, 1.2345678901234567]
    phase = np.where(np.arange(n) % 7 < 3, "move", "rivet")
    hole = np.where(phase == "rivet", np.arange(n) // 7, -1)
    return Trajectory(rate_hz=rate_hz, t=t, phase=phase, hole=hole, **ch)


def assert_same(a: Trajectory, b: Trajectory) -> None:
    assert a.rate_hz == b.rate_hz
    assert a.joint_names == b.joint_names
    np.testing.assert_array_equal(a.t, b.t)
    for name in Trajectory.CHANNELS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert list(a.phase) == list(b.phase)
    assert list(a.hole) == list(b.hole)


@pytest.mark.parametrize("n", [1, 5, formats.CHUNK_ROWS + 3])
def test_json_round_trip_is_exact(n):
    traj = synthetic(n)
    assert_same(formats.read_json(formats.write(traj, "json")), traj)


@pytest.mark.parametrize("n", [1, formats.CHUNK_ROWS * 2 + 1])
def test_csv_round_trip_is_exact(n):
    traj = synthetic(n, seed=1)
    assert_same(formats.read_csv(formats.write(traj, "csv"), traj.rate_hz), traj)


def test_json_is_columnar_with_the_documented_keys():
    doc = json.loads(formats.write(synthetic(10), "json"))
    assert list(doc) == ["joint_names", "rate_hz", "t", "q", "qd", "qdd", "tau_rigid",
                         "tau_gravity", "tau_impact", "tau_total", "deflection", "phase", "hole",
                         "events"]
    assert doc["joint_names"] == ["j1", "j2", "j3"]
    assert len(doc["q"]) == 10 and all(len(row) == 3 for row in doc["q"])
    assert set(doc["phase"]) == {"move", "rivet"}


def test_csv_has_one_header_row_and_flat_columns():
    text = formats.write(synthetic(20), "csv").decode()
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0][:7] == ["t", "q1", "q2", "q3", "qd1", "qd2", "qd3"]
    assert rows[0][-5:] == ["phase", "hole", "hole_id", "fire_s", "departure_s"]
    assert len(rows[0]) == 1 + 8 * 3 + 5
    assert len(rows) == 21 and all(len(r) == len(rows[0]) for r in rows)
    assert rows[1][-5] in ("move", "rivet") and int(rows[1][-4]) >= -1


def test_joint_trajectory_is_ros_shaped_and_carries_the_motion():
    traj = synthetic(formats.CHUNK_ROWS + 2, seed=2, rate_hz=333.0)
    doc = json.loads(formats.write(traj, "joint_trajectory", effort="rigid"))
    assert set(doc) == {"header", "joint_names", "points", "events", "phase", "hole"}
    assert doc["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "base_link"}
    p = doc["points"][1]
    assert set(p) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
    assert set(p["time_from_start"]) == {"sec", "nanosec"}
    back = formats.read_joint_trajectory(formats.write(traj, "joint_trajectory",
                                                       effort="rigid"))
    np.testing.assert_array_equal(back["q"], traj.q)
    np.testing.assert_array_equal(back["qd"], traj.qd)
    np.testing.assert_array_equal(back["qdd"], traj.qdd)
    np.testing.assert_array_equal(back["effort"], traj.tau_rigid)
    np.testing.assert_allclose(back["t"], traj.t, rtol=0, atol=1e-9)


def test_time_from_start_carries_whole_seconds():
    out = formats.time_from_start(np.array([0.0, 0.9999999999, 1.5, 12.000000001]))
    assert out == [{"sec": 0, "nanosec": 0}, {"sec": 1, "nanosec": 0},
                   {"sec": 1, "nanosec": 500_000_000}, {"sec": 12, "nanosec": 1}]


def test_write_trajectory_writes_the_download(tmp_path):
    traj = synthetic(7)
    path = tmp_path / "t.csv"
    formats.write_file(traj, "csv", path)
    assert path.read_bytes() == formats.write(traj, "csv")


EVENTS = (formats.HoleEvent(0, "a,1", 0.2, 0.25, 0.9), formats.HoleEvent(1, 'b"2', 1.1, 1.1, 1.8))


def test_effort_is_empty_by_default_and_rigid_or_total_on_request():
    traj = synthetic(30, seed=3)
    docs = {e: json.loads(formats.write(traj, "joint_trajectory", effort=e))
            for e in formats.EFFORTS}
    assert all(p["effort"] == [] for p in docs["none"]["points"])
    assert docs["none"] == json.loads(formats.write(traj, "joint_trajectory"))
    np.testing.assert_array_equal([p["effort"] for p in docs["rigid"]["points"]], traj.tau_rigid)
    np.testing.assert_array_equal([p["effort"] for p in docs["total"]["points"]], traj.tau_total)
    with pytest.raises(formats.InvalidParameterError, match="effort must be one of"):
        formats.write(traj, "joint_trajectory", effort="impact")


def test_joint_names_and_frame_are_chosen_and_checked():
    traj = synthetic(3)
    doc = json.loads(formats.write(traj, "joint_trajectory", joint_names=["a", "b", "c"],
                                   frame_id="cell/base"))
    assert doc["joint_names"] == ["a", "b", "c"] and doc["header"]["frame_id"] == "cell/base"
    assert json.loads(formats.write(traj, "json", joint_names=("x", "y", "z")))[
        "joint_names"] == ["x", "y", "z"]
    for bad in (["a", "a", "b"], ["a", "b"], ["a", "", "c"]):
        with pytest.raises(formats.InvalidParameterError, match="joint_names must be 3"):
            formats.write(traj, "joint_trajectory", joint_names=bad)


def test_events_are_in_the_json_forms_and_the_csv_columns():
    traj = synthetic(14)  # hole channel: -1 on move samples, 0 and 1 on rivet samples
    for fmt in ("json", "joint_trajectory"):
        data = formats.write(traj, fmt, events=EVENTS)
        assert formats.read_events(data) == EVENTS
        doc = json.loads(data)
        assert doc["phase"] == list(traj.phase) and doc["hole"] == list(traj.hole)
    rows = list(csv.reader(io.StringIO(formats.write(traj, "csv", events=EVENTS).decode())))
    for row in rows[1:]:
        hole = int(row[-4])
        if hole < 0:
            assert row[-3:] == ["", "", ""]
        else:
            e = EVENTS[hole]
            assert row[-3:] == [e.id, repr(e.fire_s), repr(e.departure_s)]
    assert_same(formats.read_csv(formats.write(traj, "csv", events=EVENTS), traj.rate_hz), traj)


def test_time_from_start_is_strictly_increasing_even_for_a_sub_nanosecond_last_step():
    traj = synthetic(5)
    t = traj.t.copy()
    t[-1] = t[-2] + 1e-11  # sample() appends the end when it falls just past the grid
    traj = Trajectory(**{**{k: getattr(traj, k) for k in ("rate_hz", "phase", "hole",
                                                            *Trajectory.CHANNELS)}, "t": t})
    doc = json.loads(formats.write(traj, "joint_trajectory"))
    ns = [p["time_from_start"]["sec"] * 10**9 + p["time_from_start"]["nanosec"]
          for p in doc["points"]]
    assert len(ns) == 4 and all(b > a for a, b in zip(ns, ns[1:], strict=False))
    assert doc["points"][-1]["positions"] == traj.q[-1].tolist()  # the end is kept
    assert len(doc["phase"]) == len(doc["hole"]) == 4


def _pieces_of(traj: Trajectory, cuts: list[int]):
    """A callable giving `traj` again as consecutive pieces cut at rows `cuts` (what
    PlanTrajectory.iter_sample yields), an empty piece among them."""
    edges = [0, *cuts, len(traj)]

    def piece(a: int, b: int) -> Trajectory:
        fields = {k: getattr(traj, k)[a:b] for k in ("t", "phase", "hole", *Trajectory.CHANNELS)}
        return Trajectory(rate_hz=traj.rate_hz, joint_names=traj.joint_names, **fields)

    return lambda: iter([piece(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]
                        + [piece(len(traj), len(traj))])


@pytest.mark.parametrize("fmt", formats.FORMATS)
def test_streamed_pieces_write_the_same_bytes_as_the_whole(fmt):
    """Writers fed pieces (the service's streaming downloads) write byte for byte what they
    write from the whole Trajectory, events, names, effort and the sub-nanosecond drop
    included, also where the dropped sample ends a piece."""
    traj = synthetic(formats.CHUNK_ROWS + 40)
    t = traj.t.copy()
    t[10] = t[11] - 1e-11  # sample 10 is dropped from joint_trajectory: it ends a piece below
    traj = Trajectory(**{**{k: getattr(traj, k) for k in ("rate_hz", "phase", "hole",
                                                            *Trajectory.CHANNELS)}, "t": t})
    options = {"events": EVENTS, "joint_names": ("a", "b", "c")}
    if fmt == "joint_trajectory":
        options.update(effort="total", frame_id="cell")
    whole = formats.write(traj, fmt, **options)
    for cuts in ([11], [1, 11, 12, formats.CHUNK_ROWS + 1], list(range(1, 30))):
        assert formats.write(_pieces_of(traj, cuts), fmt, **options) == whole, cuts
    if fmt == "joint_trajectory":
        assert len(json.loads(whole)["points"]) == len(traj) - 1


@pytest.mark.parametrize("fmt", formats.FORMATS)
@pytest.mark.parametrize("spool", [True, False])
def test_streamed_writers_sample_the_plan_once_when_spooling(fmt, spool, monkeypatch):
    """A streamed download asks for the pieces once (each pass samples the whole plan
    again) when it spools, and once per held-back column when it does not (json: t, then 11
    columns; joint_trajectory: the points, then phase and hole). The spooled columns go
    through temporary files, here a few bytes in memory and the rest on disk, read back in
    odd-sized blocks: the bytes are those written from the whole Trajectory either way."""
    monkeypatch.setattr(formats, "SPOOL_BYTES", 16)
    monkeypatch.setattr(formats, "READ_BYTES", 7)
    traj = synthetic(formats.CHUNK_ROWS + 40)
    options = {"events": EVENTS, "spool": spool}
    whole = formats.write(traj, fmt, **options)
    pieces = _pieces_of(traj, [5, formats.CHUNK_ROWS + 3])
    passes = []

    def counted():
        passes.append(1)
        return pieces()

    assert formats.write(counted, fmt, **options) == whole
    later = {"json": 2 + len(formats.CHANNELS), "csv": 0, "joint_trajectory": 2}[fmt]
    assert len(passes) == 1 + (0 if spool else later)


@pytest.mark.parametrize("fmt", ["json", "joint_trajectory"])
def test_a_spool_that_cannot_be_written_samples_each_column_again(fmt, monkeypatch):
    """TMPDIR full (the spool's file cannot be made): the download goes on, each held-back
    column sampled again, and its bytes are the same."""
    import tempfile  # noqa: PLC0415

    def full(*_a, **_k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(formats, "SPOOL_BYTES", 16)
    monkeypatch.setattr(tempfile, "TemporaryFile", full)  # what a spool rolls over to
    traj = synthetic(formats.CHUNK_ROWS + 40)
    whole = formats.write(traj, fmt, events=EVENTS)
    pieces = _pieces_of(traj, [5, formats.CHUNK_ROWS + 3])
    passes = []

    def counted():
        passes.append(1)
        return pieces()

    assert formats.write(counted, fmt, events=EVENTS) == whole
    assert len(passes) == 1 + {"json": 2 + len(formats.CHANNELS), "joint_trajectory": 2}[fmt]
