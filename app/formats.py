"""The three download formats of a plan's trajectory, written from (and read back to) the
planner's `Trajectory` value (API.md, "Trajectory"):

- `json`: columnar, {"joint_names", "rate_hz", "t", "q", "qd", "qdd", "tau_rigid",
  "tau_gravity", "tau_impact", "tau_total", "deflection", "phase", "hole"};
- `csv`: the same columns flattened (t,q1,q2,q3,qd1,...,phase,hole), one header row;
- `joint_trajectory`: ROS trajectory_msgs/JointTrajectory as JSON, {"joint_names", "points":
  [{"positions", "velocities", "accelerations", "effort", "time_from_start": {"sec",
  "nanosec"}}]}; `effort` is tau_rigid = M qdd + H + G, the torque the motion needs (the
  impact torque is the gun's load on the flexible joints, not a command).

Writers yield the document in chunks of rows (a download streams, however long the plan).
Floats are written with Python's shortest round-tripping repr, so `read_json` and `read_csv`
give back the very same numbers.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from planner.pattern import pattern_to_dict
from planner.request import PlanRequest
from planner.result import PlanResult
from planner.trajectory import Trajectory

FORMATS = ("json", "csv", "joint_trajectory")
MEDIA_TYPES = {"json": "application/json", "csv": "text/csv; charset=utf-8",
               "joint_trajectory": "application/json"}
SUFFIXES = {"json": "json", "csv": "csv", "joint_trajectory": "joint_trajectory.json"}
CHUNK_ROWS = 4096
CHANNELS = Trajectory.CHANNELS  # q, qd, qdd, tau_rigid, tau_gravity, tau_impact, tau_total, ...
NS = 1_000_000_000


def _dumps(value) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


def _chunks(n: int, size: int = CHUNK_ROWS) -> Iterator[slice]:
    for i in range(0, n, size):
        yield slice(i, min(i + size, n))


def _json_array(values: np.ndarray) -> Iterator[str]:
    """A JSON array of `values` (rows of a 2-d array are arrays), in chunks."""
    yield "["
    for k, sl in enumerate(_chunks(len(values))):
        yield ("," if k else "") + _dumps(values[sl].tolist())[1:-1]
    yield "]"


def csv_header(joints: int = 3) -> list[str]:
    cols = ["t"]
    for name in CHANNELS:
        cols += [f"{name}{j + 1}" for j in range(joints)]
    return cols + ["phase", "hole"]


Pieces = Callable[[], Iterator[Trajectory]]  # a fresh pass over the rows, piece by piece


def _pieces(source: Trajectory | Pieces) -> Pieces:
    """A Trajectory as one piece, or the pieces a PlanTrajectory streams."""
    if isinstance(source, Trajectory):
        return lambda: iter((source,))
    return source


def _first(pieces: Pieces) -> Trajectory:
    return next(iter(pieces()))


def iter_json(source: Trajectory | Pieces) -> Iterator[bytes]:
    """Columnar JSON: one pass over the pieces per column (the memory is one piece's)."""
    pieces = _pieces(source)
    head = _first(pieces)
    yield (f'{{"joint_names":{_dumps(list(head.joint_names))},'
           f'"rate_hz":{_dumps(float(head.rate_hz))},').encode()
    columns = [("t", "t")] + [(n, n) for n in CHANNELS] + [("phase", "phase"),
                                                          ("hole", "hole")]
    for k, (key, attr) in enumerate(columns):
        yield (("," if k else "") + f'"{key}":[').encode()
        first = True
        for piece in pieces():
            values = np.asarray(getattr(piece, attr))
            if not len(values):
                continue
            body = _dumps(values.tolist())[1:-1]
            yield (("" if first else ",") + body).encode()
            first = False
        yield b"]"
    yield b"}"


def iter_csv(source: Trajectory | Pieces) -> Iterator[bytes]:
    pieces = _pieces(source)
    header_done = False
    for traj in pieces():
        if not header_done:
            yield (",".join(csv_header(len(traj.joint_names))) + "\n").encode()
            header_done = True
        phase, hole = np.asarray(traj.phase).tolist(), np.asarray(traj.hole).tolist()
        for sl in _chunks(len(traj)):
            block = np.column_stack([traj.t[sl]] + [getattr(traj, c)[sl] for c in CHANNELS])
            rows = _dumps(block.tolist())[2:-2].split("],[")
            yield "".join(f"{r},{p},{h}\n" for r, p, h in zip(rows, phase[sl], hole[sl],
                                                               strict=True)).encode()


def _time_from_start(t: np.ndarray) -> list[dict]:
    ns = np.rint(np.asarray(t) * NS).astype(np.int64)
    return [{"sec": int(s), "nanosec": int(n)} for s, n in zip(ns // NS, ns % NS, strict=True)]


def iter_joint_trajectory(source: Trajectory | Pieces) -> Iterator[bytes]:
    pieces = _pieces(source)
    k, started = 0, False
    for traj in pieces():
        if not started:
            yield f'{{"joint_names":{_dumps(list(traj.joint_names))},"points":['.encode()
            started = True
        for sl in _chunks(len(traj)):
            points = [{"positions": p, "velocities": v, "accelerations": a, "effort": e,
                       "time_from_start": tfs}
                      for p, v, a, e, tfs in zip(traj.q[sl].tolist(), traj.qd[sl].tolist(),
                                                 traj.qdd[sl].tolist(),
                                                 traj.tau_rigid[sl].tolist(),
                                                 _time_from_start(traj.t[sl]), strict=True)]
            if points:
                yield (("," if k else "") + _dumps(points)[1:-1]).encode()
                k += 1
    yield b"]}"


WRITERS = {"json": iter_json, "csv": iter_csv, "joint_trajectory": iter_joint_trajectory}


def iter_format(source: Trajectory | Pieces, fmt: str) -> Iterator[bytes]:
    """The download of `source` (a Trajectory, or a callable giving a fresh iterator over
    its pieces, e.g. `lambda: plan_trajectory.iter_sample(rate)`) in format `fmt`, in
    chunks."""
    return WRITERS[fmt](source)


def write(traj: Trajectory, fmt: str) -> bytes:
    return b"".join(iter_format(traj, fmt))


def write_trajectory(traj: Trajectory, fmt: str, path: str | Path) -> None:
    """Write the download of `traj` in format `fmt` to `path`."""
    with Path(path).open("wb") as fh:
        for chunk in iter_format(traj, fmt):
            fh.write(chunk)


# -- the plan's JSON form (API.md's Plan, less what the service adds) --------------------------
def plan_request_to_dict(request: PlanRequest) -> dict:
    """The request as understood (every default filled in), JSON-ready."""
    return {**pattern_to_dict(request.pattern), "limits": request.limits.to_dict(),
            "start_q": request.start_q.tolist(), "options": request.options.to_dict()}


def plan_result_to_dict(result: PlanResult) -> dict:
    """What a finished plan adds to its request: order, holes, rejected, summary."""
    s = result.summary
    summary = {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in vars(s).items()}
    holes = [{**h.verdict.to_dict(), "arrival_s": h.arrival_s, "departure_s": h.departure_s,
              "fire_s": h.fire_s, "residual_tip_m": h.residual_tip_m,
              "move_backend": h.move_backend, "move_status": h.move_status}
             for h in result.holes]
    rejected = [{"id": r.id, "class": r.cls, "reason": r.reason} for r in result.rejected]
    return {"order": list(result.order), "holes": holes, "rejected": rejected,
            "summary": summary, "stage_times_s": dict(result.stage_times_s)}


def plan_to_dict(result: PlanResult) -> dict:
    """API.md's Plan for a finished plan, less the service's id, created and links."""
    return {"status": "done", "progress": 1.0, "error": None,
            "request": plan_request_to_dict(result.request), **plan_result_to_dict(result)}



# -- readers (round trips in the tests; a client's own parser should agree) ----------------
def _trajectory(rate_hz: float, columns: dict, phase, hole, joint_names) -> Trajectory:
    arrays = {name: np.asarray(columns[name], dtype=float).reshape(-1, len(joint_names))
              for name in CHANNELS}
    return Trajectory(rate_hz=float(rate_hz), t=np.asarray(columns["t"], dtype=float),
                      phase=np.asarray(phase, dtype=str), hole=np.asarray(hole, dtype=int),
                      joint_names=tuple(joint_names), **arrays)


def read_json(data: bytes | str) -> Trajectory:
    doc = json.loads(data)
    return _trajectory(doc["rate_hz"], doc, doc["phase"], doc["hole"], doc["joint_names"])


def read_csv(data: bytes | str, rate_hz: float) -> Trajectory:
    """A `Trajectory` from the CSV download (which does not carry its rate: pass it)."""
    text = data.decode() if isinstance(data, bytes) else data
    rows = list(csv.reader(io.StringIO(text)))
    header, body = rows[0], rows[1:]
    joints = (len(header) - 3) // len(CHANNELS)
    if header != csv_header(joints):
        raise ValueError(f"unexpected CSV header {header}")
    nums = np.array([[float(x) for x in r[:-2]] for r in body]).reshape(len(body), -1)
    columns = {"t": nums[:, 0]}
    for k, name in enumerate(CHANNELS):
        columns[name] = nums[:, 1 + joints * k: 1 + joints * (k + 1)]
    names = tuple(f"j{j + 1}" for j in range(joints))
    return _trajectory(rate_hz, columns, [r[-2] for r in body], [int(r[-1]) for r in body],
                       names)


def read_joint_trajectory(data: bytes | str) -> dict[str, np.ndarray | tuple]:
    """{"joint_names", "t" (n,), "q", "qd", "qdd", "effort" (n, 3)} from the ROS form."""
    doc = json.loads(data)
    pts = doc["points"]
    t = np.array([p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] / NS
                  for p in pts])
    out: dict[str, np.ndarray | tuple] = {"joint_names": tuple(doc["joint_names"]), "t": t}
    for key, name in (("q", "positions"), ("qd", "velocities"), ("qdd", "accelerations"),
                      ("effort", "effort")):
        out[key] = np.array([p[name] for p in pts], dtype=float).reshape(len(pts), -1)
    return out
