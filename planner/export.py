"""The three download formats of a plan's trajectory, written from (and read back to) the
planner's `Trajectory` value (API.md, "Trajectory"). The service and `rivetplan` both use them.

- `json`: columnar, {"joint_names", "rate_hz", "t", "q", "qd", "qdd", "tau_rigid",
  "tau_gravity", "tau_impact", "tau_total", "deflection", "phase", "hole", "events"};
- `csv`: the same columns flattened (t,q1,q2,q3,qd1,...,phase,hole), then per sample the
  hole's `hole_id`, `fire_s` and `departure_s` (empty while moving); one header row;
- `joint_trajectory`: ROS 2 `trajectory_msgs/msg/JointTrajectory` as JSON, {"header":
  {"stamp": {"sec": 0, "nanosec": 0}, "frame_id"}, "joint_names", "points": [{"positions",
  "velocities", "accelerations", "effort", "time_from_start": {"sec", "nanosec"}}]}, plus the
  companion keys "events", "phase" and "hole" (per point; not message fields: a client drops
  them before it builds the message). time_from_start is rounded to the nanosecond and
  strictly increasing: a sample less than half a nanosecond before the next is left out.

`effort` (joint_trajectory only) says what each point's `effort` holds, [N m]:
- `none` (default): empty. A ROS 2 joint_trajectory_controller rejects effort unless it
  commands the `effort` interface, and a point carries positions[, velocities[,
  accelerations]] or positions[, effort];
- `rigid`: tau_rigid = M qdd + H + G, the torque the rigid motion needs;
- `total`: tau_total = tau_rigid + the gun's impact torque J^T e F(t) while it fires.

`events` (json and joint_trajectory): per planned hole, in planned order, {"index" (into the
order, the `hole` channel's value), "id", "arrival_s", "fire_s" (first blow), "departure_s"
(the blow train's window ends)}, seconds on the trajectory's clock (time_from_start).

Writers yield the document in chunks of rows (a download streams, however long the plan).
They take a `Trajectory` or a callable giving a fresh iterator over its pieces
(`PlanTrajectory.iter_sample`): the rows are then sampled a piece at a time as they are
written, and the memory does not grow with the plan's length. The columnar documents (json,
and joint_trajectory's companion keys) send their first column as it is sampled; with `spool`
(the default) they keep the others' text in temporary files (in memory up to SPOOL_BYTES each,
then on disk: about the document's size) until it is their turn, so that a plan is sampled
once, and without it they sample it again for each column (json: 11 passes; no disk).
Floats are written with Python's shortest round-tripping repr, so `read_json` and `read_csv`
give back the very same numbers.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.errors import InvalidParameterError
from planner.pattern import pattern_to_dict
from planner.request import PlanRequest
from planner.result import PlanResult
from planner.trajectory import JOINT_NAMES, Trajectory

logger = logging.getLogger(__name__)

FORMATS = ("json", "csv", "joint_trajectory")
EFFORTS = ("none", "rigid", "total")
MEDIA_TYPES = {"json": "application/json", "csv": "text/csv; charset=utf-8",
               "joint_trajectory": "application/json"}
SUFFIXES = {"json": "json", "csv": "csv", "joint_trajectory": "joint_trajectory.json"}
DEFAULT_FRAME_ID = "base_link"
CHUNK_ROWS = 4096
SPOOL_BYTES = 1 << 20  # a held-back column's text in memory up to this, then on disk
READ_BYTES = 1 << 16  # a held-back column is sent in blocks of this size
CHANNELS = Trajectory.CHANNELS  # q, qd, qdd, tau_rigid, tau_gravity, tau_impact, tau_total, ...
EVENT_COLUMNS = ("hole_id", "fire_s", "departure_s")
NS = 1_000_000_000


@dataclass(frozen=True)
class HoleEvent:
    """When the gun works at one planned hole, on the trajectory's clock.

    index : int -- position in the plan's order (the trajectory's `hole` channel)
    id : str -- the hole's id
    arrival_s, fire_s, departure_s : float, [s] -- the move ends; the first blow; the blow
        train's window ends
    """

    index: int
    id: str
    arrival_s: float
    fire_s: float
    departure_s: float

    def to_dict(self) -> dict:
        return {"index": self.index, "id": self.id, "arrival_s": self.arrival_s,
                "fire_s": self.fire_s, "departure_s": self.departure_s}

    @staticmethod
    def from_dict(d: dict, index: int) -> HoleEvent:
        return HoleEvent(index, str(d["id"]), float(d["arrival_s"]), float(d["fire_s"]),
                         float(d["departure_s"]))


def events_of(holes: Iterable) -> tuple[HoleEvent, ...]:
    """HoleEvents of planned holes in order: `planner.result.PlannedHole`s or their dicts."""
    out = []
    for k, h in enumerate(holes):
        if isinstance(h, dict):
            out.append(HoleEvent.from_dict(h, k))
        else:
            out.append(HoleEvent(k, h.verdict.id, float(h.arrival_s), float(h.fire_s),
                                 float(h.departure_s)))
    return tuple(out)


def robot_joint_names(robot) -> tuple[str, ...]:
    """The robot model's joint names (its `joint_names` where it has them, else j1..j3)."""
    return tuple(getattr(robot, "joint_names", None) or JOINT_NAMES)


def check_joint_names(names: Sequence[str], n_dof: int = len(JOINT_NAMES)) -> tuple[str, ...]:
    """`names` as a tuple: n_dof distinct non-empty strings; else InvalidParameterError."""
    names = tuple(names)
    if (len(names) != n_dof or len(set(names)) != n_dof
            or not all(isinstance(n, str) and n.strip() for n in names)):
        raise InvalidParameterError(
            f"joint_names must be {n_dof} distinct non-empty names, got {list(names)!r}",
            [{"field": "joint_names", "value": list(names)}])
    return names


def check_effort(effort: str) -> str:
    if effort not in EFFORTS:
        raise InvalidParameterError(f"effort must be one of {list(EFFORTS)}, got {effort!r}",
                                    [{"field": "effort", "value": effort}])
    return effort


def _dumps(value) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


def _chunks(n: int, size: int = CHUNK_ROWS) -> Iterator[slice]:
    for i in range(0, n, size):
        yield slice(i, min(i + size, n))


Pieces = Callable[[], Iterator[Trajectory]]  # a fresh pass over the rows, piece by piece
Source = Trajectory | Pieces


def _pieces(source: Source) -> Pieces:
    """A Trajectory as one piece, or the pieces a PlanTrajectory streams (a callable giving
    a fresh iterator, e.g. `lambda: plan_trajectory.iter_sample(rate_hz)`)."""
    if isinstance(source, Trajectory):
        return lambda: iter((source,))
    return source


def _first(pieces: Pieces) -> Trajectory:
    return next(iter(pieces()))


class _Columns:
    """JSON arrays of columns 1.. sent after a first part of the document that one pass over
    the pieces writes. With `spool` that pass also keeps their text, in temporary files (in
    memory up to SPOOL_BYTES each, then on disk), and each is sent from its file; without,
    each column takes one more pass of its own (a plan sampled again per column: no disk).

    passes : callable giving a fresh iterator of (piece, the indices of its rows to write,
        or None for all); getters[k](piece) : column k's values of a piece (k >= 1)
    """

    def __init__(self, stack: ExitStack, passes, getters: dict, spool: bool):
        self.passes, self.getters, self.spool = passes, getters, spool
        self.files = {k: stack.enter_context(tempfile.SpooledTemporaryFile(SPOOL_BYTES))
                      for k in getters} if spool else {}
        self.started = dict.fromkeys(getters, False)

    def _text(self, k: int, piece: Trajectory, keep) -> bytes:
        values = np.asarray(self.getters[k](piece))
        values = values if keep is None else values[keep]
        if not len(values):
            return b""
        text = _json_text(values, first=not self.started[k])
        self.started[k] = True
        return text.encode()

    def add(self, piece: Trajectory, keep=None) -> None:
        """The first pass's piece: every column's text kept (with `spool`). A temporary file
        that cannot be written (TMPDIR full or read-only) ends the spooling: nothing of
        these columns was sent yet, so each is then sampled again, the same bytes."""
        if not self.spool:
            return
        try:
            for k, f in self.files.items():
                f.write(self._text(k, piece, keep))
        except OSError as exc:
            logger.warning("download spool failed (%s): sampling each column again", exc)
            self.spool = False
            self.started = dict.fromkeys(self.getters, False)
            for f in self.files.values():
                f.close()

    def held(self, k: int) -> Iterator[bytes]:
        """Column k's JSON array."""
        yield b"["
        if self.spool:
            f = self.files[k]
            f.seek(0)
            while block := f.read(READ_BYTES):
                yield block
        else:
            for piece, keep in self.passes():
                if text := self._text(k, piece, keep):
                    yield text
        yield b"]"


def _json_text(values, first: bool) -> str:
    """Values as the continuation of a JSON array's elements (rows of 2-d values are arrays)."""
    return "".join(("" if first and i == 0 else ",") + _dumps(values[sl].tolist())[1:-1]
                   for i, sl in enumerate(_chunks(len(values))))


def csv_header(joints: int = 3, events: bool = True) -> list[str]:
    cols = ["t"]
    for name in CHANNELS:
        cols += [f"{name}{j + 1}" for j in range(joints)]
    return cols + ["phase", "hole"] + (list(EVENT_COLUMNS) if events else [])


def _events_json(events: Sequence[HoleEvent]) -> str:
    return _dumps([e.to_dict() for e in events])


def iter_json(source: Source, *, events: Sequence[HoleEvent] = (),
              joint_names: Sequence[str] | None = None, spool: bool = True) -> Iterator[bytes]:
    """Columnar JSON: t as the pieces are sampled, then the other columns (`_Columns`: kept
    from that one pass with `spool` and a streamed source, else one pass each; the memory is
    one piece's, and the spooled columns' SPOOL_BYTES each)."""
    pieces = _pieces(source)
    keys = ("t", *CHANNELS, "phase", "hole")
    getters = {k: (lambda p, key=key: getattr(p, key)) for k, key in enumerate(keys) if k}
    with ExitStack() as stack:
        cols = _Columns(stack, lambda: ((p, None) for p in pieces()), getters,
                        spool and not isinstance(source, Trajectory))
        head, first = None, True
        for piece in pieces():
            if head is None:
                head = piece
                names = list(joint_names or head.joint_names)
                yield (f'{{"joint_names":{_dumps(names)},'
                       f'"rate_hz":{_dumps(float(head.rate_hz))},"t":[').encode()
            if len(piece):
                yield _json_text(np.asarray(piece.t), first).encode()
                first = False
            cols.add(piece)
        if head is None:
            _first(pieces)  # no piece at all: the same error as a writer always gave
        yield b"]"
        for k, key in enumerate(keys[1:], start=1):
            yield f',"{key}":'.encode()
            yield from cols.held(k)
    yield b',"events":' + _events_json(events).encode() + b"}"


def _csv_event_cells(events: Sequence[HoleEvent]) -> dict[int, str]:
    """hole index -> 'hole_id,fire_s,departure_s' (CSV-quoted id)."""
    cells = {}
    for e in events:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="").writerow([e.id])
        cells[e.index] = f"{buf.getvalue()},{float(e.fire_s)!r},{float(e.departure_s)!r}"
    return cells


def iter_csv(source: Source, *, events: Sequence[HoleEvent] = (),
             joint_names: Sequence[str] | None = None) -> Iterator[bytes]:
    del joint_names  # the columns are numbered q1..q3, as API.md fixes them
    cells = _csv_event_cells(events)
    header_done = False
    for traj in _pieces(source)():
        if not header_done:
            joints = traj.q.shape[1] if traj.q.ndim == 2 else 3
            yield (",".join(csv_header(joints)) + "\n").encode()
            header_done = True
        phase, hole = np.asarray(traj.phase).tolist(), np.asarray(traj.hole).tolist()
        for sl in _chunks(len(traj)):
            block = np.column_stack([traj.t[sl]] + [getattr(traj, c)[sl] for c in CHANNELS])
            rows = _dumps(block.tolist())[2:-2].split("],[")
            yield "".join(f"{r},{p},{h},{cells.get(h, ',,')}\n"
                          for r, p, h in zip(rows, phase[sl], hole[sl], strict=True)).encode()


def time_from_start(t: np.ndarray) -> list[dict]:
    """builtin_interfaces/Duration {"sec", "nanosec"} of times t (n,), [s], rounded to 1 ns."""
    ns = np.rint(np.asarray(t) * NS).astype(np.int64)
    return [{"sec": int(s), "nanosec": int(n)} for s, n in zip(ns // NS, ns % NS, strict=True)]


def ros_points(t: np.ndarray, next_t: float | None = None) -> np.ndarray:
    """Indices of the samples at times t (n,), [s], that become JointTrajectory points: all but
    a sample whose time rounds to the same nanosecond as the next one's (a controller needs
    strictly increasing time_from_start; the later sample, the end of a segment, is kept).
    next_t: the time of the sample after t's last (a streamed piece's successor), if any."""
    ns = np.rint(np.asarray(t) * NS).astype(np.int64)
    if not ns.size:
        return np.arange(0)
    last = next_t is None or int(np.rint(float(next_t) * NS)) != int(ns[-1])
    return np.flatnonzero(np.r_[ns[1:] != ns[:-1], last])


def _ros_pieces(pieces: Pieces) -> Iterator[tuple[Trajectory, np.ndarray]]:
    """(piece, the indices of its samples that become points), one piece of look-ahead: a
    piece's last sample is dropped when it rounds to the next piece's first."""
    prev = None
    for piece in pieces():
        if not len(piece):
            continue
        if prev is not None:
            yield prev, ros_points(prev.t, float(piece.t[0]))
        prev = piece
    if prev is not None:
        yield prev, ros_points(prev.t)


def iter_joint_trajectory(source: Source, *, events: Sequence[HoleEvent] = (),
                          joint_names: Sequence[str] | None = None,
                          frame_id: str = DEFAULT_FRAME_ID,
                          effort: str = "none", spool: bool = True) -> Iterator[bytes]:
    """ROS 2 JointTrajectory JSON: the points as the pieces are sampled, then the companion
    phase and hole (`_Columns`, as `iter_json`; the memory is one piece's, twice)."""
    effort = check_effort(effort)
    pieces = _pieces(source)
    header = {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id}

    def head(names) -> bytes:
        return (f'{{"header":{_dumps(header)},"joint_names":{_dumps(list(names))},'
                f'"points":[').encode()

    with ExitStack() as stack:
        cols = _Columns(stack, lambda: _ros_pieces(pieces),
                        {1: lambda p: p.phase, 2: lambda p: p.hole},
                        spool and not isinstance(source, Trajectory))
        k = 0
        started = bool(joint_names)
        if started:  # sent before any sampling: the first byte at once
            yield head(joint_names)
        for traj, keep in _ros_pieces(pieces):
            if not started:
                yield head(traj.joint_names)
                started = True
            tau = {"rigid": traj.tau_rigid, "total": traj.tau_total}.get(effort)
            for sl in _chunks(len(keep)):
                idx = keep[sl]
                efforts = tau[idx].tolist() if tau is not None else [[]] * idx.size
                points = [{"positions": p, "velocities": v, "accelerations": a, "effort": e,
                           "time_from_start": tfs}
                          for p, v, a, e, tfs in zip(traj.q[idx].tolist(), traj.qd[idx].tolist(),
                                                     traj.qdd[idx].tolist(), efforts,
                                                     time_from_start(traj.t[idx]), strict=True)]
                yield (("," if k else "") + _dumps(points)[1:-1]).encode()
                k += 1
            cols.add(traj, keep)
        if not started:  # no sample at all: the joint names of the (empty) first piece
            yield head(_first(pieces).joint_names)
        yield b'],"events":' + _events_json(events).encode()
        for c, key in ((1, "phase"), (2, "hole")):
            yield f',"{key}":'.encode()
            yield from cols.held(c)
    yield b"}"


WRITERS = {"json": iter_json, "csv": iter_csv, "joint_trajectory": iter_joint_trajectory}


def iter_format(source: Source, fmt: str, *, events: Sequence[HoleEvent] = (),
                joint_names: Sequence[str] | None = None, frame_id: str = DEFAULT_FRAME_ID,
                effort: str = "none", spool: bool = True) -> Iterator[bytes]:
    """The download of `source` in format `fmt` (one of FORMATS), in chunks.

    source : a Trajectory, or a callable giving a fresh iterator over its pieces (e.g.
        `lambda: plan_trajectory.iter_sample(rate_hz, rows)`): the writers then sample the
        rows as they are sent, and the memory does not grow with the plan's length;
    events : the planned holes' HoleEvents; joint_names : override of the joint names;
    frame_id, effort : joint_trajectory only (the header's frame; what `effort` holds);
    spool : a streamed json or joint_trajectory document keeps its later columns in temporary
        files (disk about the document's size) instead of sampling the plan again per column.
    The arguments are checked here, before the first chunk (InvalidParameterError).
    """
    if fmt not in WRITERS:
        raise InvalidParameterError(f"format must be one of {list(FORMATS)}, got {fmt!r}",
                                    [{"field": "format", "value": fmt}])
    if joint_names is not None:
        n_dof = len(source.joint_names) if isinstance(source, Trajectory) else len(JOINT_NAMES)
        joint_names = check_joint_names(joint_names, n_dof)
    if fmt == "joint_trajectory":
        return iter_joint_trajectory(source, events=events, joint_names=joint_names,
                                     frame_id=frame_id, effort=check_effort(effort),
                                     spool=spool)
    check_effort(effort)
    if fmt == "json":
        return iter_json(source, events=events, joint_names=joint_names, spool=spool)
    return WRITERS[fmt](source, events=events, joint_names=joint_names)


def write(source: Source, fmt: str, **options) -> bytes:
    """The whole download of `source` in format `fmt` (options: see `iter_format`)."""
    return b"".join(iter_format(source, fmt, **options))


def write_file(source: Source, fmt: str, path: str | Path, **options) -> None:
    """Write the download of `source` in format `fmt` to `path`, chunk by chunk."""
    with Path(path).open("wb") as fh:
        for chunk in iter_format(source, fmt, **options):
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


def read_events(data: bytes | str) -> tuple[HoleEvent, ...]:
    """The HoleEvents of a json or joint_trajectory download."""
    return tuple(HoleEvent(**e) for e in json.loads(data)["events"])


def read_csv(data: bytes | str, rate_hz: float) -> Trajectory:
    """A `Trajectory` from the CSV download (which does not carry its rate: pass it)."""
    text = data.decode() if isinstance(data, bytes) else data
    rows = list(csv.reader(io.StringIO(text)))
    header, body = rows[0], rows[1:]
    extra = len(EVENT_COLUMNS) if header[-len(EVENT_COLUMNS):] == list(EVENT_COLUMNS) else 0
    joints = (len(header) - 3 - extra) // len(CHANNELS)
    if header != csv_header(joints, events=bool(extra)):
        raise ValueError(f"unexpected CSV header {header}")
    tail = 2 + extra
    nums = np.array([[float(x) for x in r[:-tail]] for r in body]).reshape(len(body), -1)
    columns = {"t": nums[:, 0]}
    for k, name in enumerate(CHANNELS):
        columns[name] = nums[:, 1 + joints * k: 1 + joints * (k + 1)]
    names = tuple(f"j{j + 1}" for j in range(joints))
    return _trajectory(rate_hz, columns, [r[-tail] for r in body],
                       [int(r[-tail + 1]) for r in body], names)


def read_joint_trajectory(data: bytes | str) -> dict[str, np.ndarray | tuple]:
    """{"joint_names", "frame_id", "t" (n,), "q", "qd", "qdd" (n, 3), "effort" (n, 3) or
    (n, 0)} from the ROS form."""
    doc = json.loads(data)
    pts = doc["points"]
    t = np.array([p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] / NS
                  for p in pts])
    out: dict[str, np.ndarray | tuple] = {"joint_names": tuple(doc["joint_names"]),
                                          "frame_id": doc["header"]["frame_id"], "t": t}
    for key, name in (("q", "positions"), ("qd", "velocities"), ("qdd", "accelerations"),
                      ("effort", "effort")):
        out[key] = np.array([p[name] for p in pts], dtype=float).reshape(len(pts), -1)
    return out
