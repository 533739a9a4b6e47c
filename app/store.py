"""The plan store: SQLAlchemy 2.x, SQLite in the data directory by default, PostgreSQL by URL.

One row per plan: the request as understood, the result (order, holes, rejected, summary), the
error of a failed plan, and the trajectory. A finished plan is written in one transaction (the
row's status, result and trajectory together), so a crash never leaves half a plan; SQLite runs
in WAL mode with synchronous=FULL, so a committed plan survives a power cut.

The trajectory is stored as its segments, not as samples: every move's piecewise-constant-jerk
profile (knots, q, qd, qdd, jerk) with the inputs that made it, every dwell's pose, push
direction, gun and settling time, and each segment's target modes. `decode_trajectory` rebuilds
the planner's `PlanTrajectory` from them, so a download at any rate is exactly what the planner
samples at that rate, and a plan takes a few kilobytes per hole (the service bench's 100-hole
OCP plan: 0.40 MB). The encoding is JSON written by orjson (every float in its shortest
round-tripping form, which reads back bit for bit, at ~10x the speed of the json module; a
document with a non-finite number, which orjson would write as null, by the json module as
before) and compressed with zlib at level 1: `python bench/store.py` encodes that plan in
18 ms, against 85 ms and 0.36 MB with the json module and level 6. No pickle, readable by any
later version that knows the format number.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import socket
import threading
import time
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

import numpy as np
import orjson
from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    Integer,
    LargeBinary,
    String,
    create_engine,
    event,
    exc,
    inspect,
    select,
    text,
    update,
)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, deferred, mapped_column, sessionmaker

from app.errors import StoreFullError, StoreUnavailableError
from dynamics.errors import InvalidParameterError
from dynamics.impact import Gun
from dynamics.response import TargetModes
from dynamics.robot import Limits, RobotModel
from planner.motion.move import (
    Arrival,
    Move,
    Profile,
    arrival_from_state,
    fast_target_modes,
    residual_of,
)
from planner.motion.request import MoveOptions, MoveRequest
from planner.trajectory import DwellSegment, MoveSegment, PlanTrajectory

logger = logging.getLogger(__name__)

TRAJECTORY_FORMAT = 1
STALE_GRACE_S = 60.0  # a running plan this long past its time limit has lost its worker


class Base(DeclarativeBase):
    pass


class PlanRow(Base):
    __tablename__ = "plans"

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    created: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)
    updated: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    status: Mapped[str] = mapped_column(String(16), index=True)
    progress: Mapped[float] = mapped_column(Float)
    n_holes: Mapped[int] = mapped_column(Integer)
    time_limit_s: Mapped[float] = mapped_column(Float)
    request: Mapped[dict] = mapped_column(JSON)
    summary: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    result: Mapped[dict | None] = deferred(mapped_column(JSON, nullable=True))
    error: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    trajectory: Mapped[bytes | None] = deferred(mapped_column(LargeBinary, nullable=True))
    owner: Mapped[str | None] = mapped_column(String(96), nullable=True)  # who runs it


def _start_ticks(pid: int) -> str | None:
    """A process's start time in clock ticks since boot (/proc), or None: with the pid it
    names one process, even after its pid is reused."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[19].decode()
    except (OSError, IndexError):
        return None


OWNER = f"{socket.gethostname()}:{os.getpid()}:{_start_ticks(os.getpid())}"


def owner_alive(owner: str | None) -> bool | None:
    """True / False for an owner on this host (its process runs / is gone); None for one on
    another host (not knowable here)."""
    if not owner:
        return False  # written before owners were recorded: a process of an older version
    host, _, rest = owner.partition(":")
    if host != socket.gethostname():
        return None
    pid_s, _, ticks = rest.partition(":")
    try:
        pid = int(pid_s)
    except ValueError:
        return False
    return _start_ticks(pid) == ticks if ticks != "None" else os.path.exists(f"/proc/{pid}")


def check_storable(doc: Any, what: str) -> None:
    """Refuse (422) a document that would not read back: strict JSON, valid UTF-8."""
    try:
        json.dumps(doc, allow_nan=False, ensure_ascii=False, default=_no_default).encode()
    except (ValueError, TypeError, UnicodeEncodeError) as e:
        raise InvalidParameterError(f"the plan's {what} cannot be stored: {e}",
                                    [{"field": what, "error": str(e)[:200]}]) from None


def _no_default(value):
    if isinstance(value, datetime):
        return value.isoformat()
    raise TypeError(f"not JSON: {type(value).__name__}")


@dataclass(frozen=True)
class PlanRecord:
    """A stored plan, as plain JSON-ready values (the trajectory stays in the store)."""

    id: str
    created: datetime
    status: str
    progress: float
    request: dict
    summary: dict | None
    result: dict | None
    error: dict | None


def _now() -> datetime:
    return datetime.now(UTC)


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=FULL")
    cursor.execute("PRAGMA busy_timeout=10000")
    cursor.close()


def sqlite_file(url) -> Path | None:
    """The file of a SQLite URL (str or URL): its database, or the path of a URI filename
    (`sqlite:///file:PATH?mode=...&uri=true`, which would otherwise be taken for a folder
    named "file:"); None for another database or one in memory."""
    parsed = make_url(url)
    db = parsed.database
    if parsed.get_backend_name() != "sqlite" or not db or db == ":memory:":
        return None
    if str(parsed.query.get("uri", "")).lower() in ("true", "1") and db.startswith("file:"):
        path = unquote(urlsplit(db).path)
        if not path or path == ":memory:" or parsed.query.get("mode") == "memory":
            return None
        return Path(path)
    return Path(db)


def make_engine(url: str) -> Engine:
    """An engine for `url`; SQLite files get their directory, WAL and synchronous=FULL."""
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        if (path := sqlite_file(parsed)) is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 10})
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    return create_engine(url, pool_pre_ping=True)


FULL_MARKERS = ("disk is full", "database or disk is full", "no space left", "disk full")
READ_ONLY_MARKERS = ("readonly", "read-only", "read only")


def store_error(e: Exception, doing: str) -> StoreUnavailableError:
    """The typed error of a failed store operation: 507 on a full disk, else 503."""
    text_ = str(getattr(e, "orig", None) or e)
    low = text_.lower()
    if any(m in low for m in FULL_MARKERS):
        return StoreFullError(f"the plan store's disk is full while {doing}: {text_[:200]}",
                              [{"resource": "store", "operation": doing}])
    why = "read-only" if any(m in low for m in READ_ONLY_MARKERS) else "failing"
    return StoreUnavailableError(f"the plan store is {why} while {doing}: {text_[:200]}",
                                 [{"resource": "store", "operation": doing}])


class Store:
    """Plans in a SQL database; every method is one transaction. A failed write raises
    StoreFullError (507) or StoreUnavailableError (503), and `problem()` reports it (and a
    store that cannot be written) until a write succeeds again."""

    def __init__(self, url: str, min_free_bytes: int = 0) -> None:
        self.engine = make_engine(url)
        try:
            Base.metadata.create_all(self.engine)
        except exc.DatabaseError:  # another worker or server made it first: it is there now
            # (PostgreSQL: two CREATE TABLEs at once fail the later one with a unique
            # violation in pg_type, an IntegrityError; SQLite: "table already exists")
            Base.metadata.create_all(self.engine)
        self._add_owner_column()
        self._session = sessionmaker(self.engine, expire_on_commit=False)
        self.min_free_bytes = min_free_bytes
        self._file = sqlite_file(url)
        self._last_error: StoreUnavailableError | None = None
        self._checked: tuple[float, StoreUnavailableError | None] = (-1e9, None)
        self._lock = threading.Lock()

    def _add_owner_column(self) -> None:
        """Stores made before plans recorded their owner get the column."""
        if "owner" in {c["name"] for c in inspect(self.engine).get_columns("plans")}:
            return
        try:
            with self.engine.begin() as conn:
                conn.execute(text("ALTER TABLE plans ADD COLUMN owner VARCHAR(96)"))
        except (exc.OperationalError, exc.ProgrammingError):  # another worker added it
            pass

    @contextmanager
    def _tx(self, doing: str = "reading") -> Iterator[Session]:
        try:
            with self._session.begin() as session:
                yield session
        except (exc.OperationalError, exc.DatabaseError, OSError) as e:
            err = store_error(e, doing)
            if doing != "reading":
                self._last_error = err
            raise err from e
        if doing != "reading":
            self._last_error = None

    def problem(self, max_age_s: float = 1.0) -> StoreUnavailableError | None:
        """Why the store cannot take a plan now (None: it can): its last write failed, its
        file or directory is not writable, or its disk has less than `min_free_bytes` free.
        Cheap (no write, no lock on the database); the file checks are cached `max_age_s`."""
        if self._last_error is not None:
            return self._last_error
        now = time.monotonic()
        with self._lock:
            if now - self._checked[0] < max_age_s:
                return self._checked[1]
            found = self._check_file()
            self._checked = (now, found)
        return found

    def _check_file(self) -> StoreUnavailableError | None:
        if self._file is None:
            return None
        folder = self._file.parent
        for path in (self._file, folder):
            if path.exists() and not os.access(path, os.W_OK):
                return StoreUnavailableError(f"the plan store {path} is not writable",
                                             [{"resource": "store", "path": str(path)}])
        try:
            free = shutil.disk_usage(folder).free
        except OSError as e:
            return StoreUnavailableError(f"the plan store's folder {folder}: {e}",
                                         [{"resource": "store", "path": str(folder)}])
        if free < self.min_free_bytes:
            return StoreFullError(
                f"the plan store's disk has {free} bytes free, below {self.min_free_bytes} "
                "(RIVETPLAN_MIN_FREE_BYTES)", [{"resource": "store", "path": str(folder),
                                                "free_bytes": free,
                                                "min_free_bytes": self.min_free_bytes}])
        return None

    def close(self) -> None:
        self.engine.dispose()

    # -- writes ----------------------------------------------------------------------------
    def add_running(self, plan_id: str, created: datetime, request: dict, n_holes: int,
                    time_limit_s: float) -> None:
        """A background plan that has just been accepted."""
        check_storable(request, "request")
        with self._tx("storing a new plan") as s:
            s.add(PlanRow(id=plan_id, created=created, updated=_now(), status="running",
                          progress=0.0, n_holes=n_holes, time_limit_s=time_limit_s,
                          request=request, owner=OWNER))

    def add_done(self, plan_id: str, created: datetime, request: dict, n_holes: int,
                 time_limit_s: float, result: dict, trajectory: bytes) -> None:
        """A finished synchronous plan, in one transaction."""
        check_storable(request, "request")
        check_storable(result, "result")
        with self._tx("storing a computed plan") as s:
            s.add(PlanRow(id=plan_id, created=created, updated=_now(), status="done",
                          progress=1.0, n_holes=n_holes, time_limit_s=time_limit_s,
                          request=request, summary=result["summary"], result=result,
                          trajectory=trajectory))

    def set_progress(self, plan_id: str, progress: float) -> None:
        with self._tx("recording progress") as s:
            s.execute(update(PlanRow).where(PlanRow.id == plan_id, PlanRow.status == "running")
                      .values(progress=float(progress), updated=_now()))

    def finish(self, plan_id: str, result: dict, trajectory: bytes) -> None:
        """A background plan done: status, result and trajectory in one transaction."""
        check_storable(result, "result")
        with self._tx("storing a computed plan") as s:
            s.execute(update(PlanRow).where(PlanRow.id == plan_id).values(
                status="done", progress=1.0, updated=_now(), summary=result["summary"],
                result=result, trajectory=trajectory))

    def fail(self, plan_id: str, error: dict) -> None:
        with self._tx("recording a failure") as s:
            s.execute(update(PlanRow).where(PlanRow.id == plan_id, PlanRow.status == "running")
                      .values(status="failed", updated=_now(), error=error))

    def fail_stale(self, error: dict, now: datetime | None = None) -> int:
        """Fail running plans whose process is gone: at once when it ran on this host (or
        recorded no owner), else past their time limit plus STALE_GRACE_S; the number failed."""
        now = now or _now()
        with self._tx("failing interrupted plans") as s:
            rows = s.execute(select(PlanRow.id, PlanRow.created, PlanRow.time_limit_s,
                                    PlanRow.owner).where(PlanRow.status == "running")).all()
            stale = [r.id for r in rows
                     if (r.owner != OWNER and owner_alive(r.owner) is False)
                     or _aware(r.created) + timedelta(seconds=r.time_limit_s + STALE_GRACE_S)
                     < now]
            if stale:
                s.execute(update(PlanRow).where(PlanRow.id.in_(stale),
                                                PlanRow.status == "running")
                          .values(status="failed", updated=now, error=error))
        if stale:
            logger.warning("failed %d plans whose worker is gone: %s", len(stale), stale)
        return len(stale)

    # -- reads -----------------------------------------------------------------------------
    def get(self, plan_id: str) -> PlanRecord | None:
        with self._tx() as s:
            row = s.get(PlanRow, plan_id)
            if row is None:
                return None
            return PlanRecord(row.id, _aware(row.created), row.status, row.progress,
                              row.request, row.summary, row.result, row.error)

    def list(self, limit: int = 100, offset: int = 0) -> list[dict[str, Any]]:
        """{id, created, status, summary} newest first."""
        with self._tx() as s:
            rows = s.execute(select(PlanRow.id, PlanRow.created, PlanRow.status, PlanRow.summary)
                             .order_by(PlanRow.created.desc(), PlanRow.id)
                             .limit(limit).offset(offset)).all()
        return [{"id": r.id, "created": _aware(r.created), "status": r.status,
                 "summary": r.summary} for r in rows]

    def trajectory(self, plan_id: str) -> bytes | None:
        with self._tx() as s:
            return s.execute(select(PlanRow.trajectory).where(PlanRow.id == plan_id)).scalar()


# -- the trajectory, as its segments ---------------------------------------------------------
def _arr(a) -> np.ndarray:
    """`a` as orjson writes it, a list of lists: contiguous float64 (no Python lists: a
    500-hole plan's million small lists kept the garbage collector busy for 0.12 s)."""
    return np.ascontiguousarray(np.asarray(a, dtype=float))


def _all_finite(x) -> bool:
    """Whether every number in a document (dicts, lists, arrays, scalars) is finite."""
    if isinstance(x, np.ndarray):
        return bool(np.isfinite(x).all())
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, dict):
        return all(_all_finite(v) for v in x.values())
    if isinstance(x, list | tuple):
        return all(_all_finite(v) for v in x)
    return True


def _json_bytes(doc: dict) -> bytes:
    """orjson's text of `doc`; the json module's where a number is not finite (orjson would
    write null: a move option of math.inf, "no bound", must read back as inf)."""
    if _all_finite(doc):
        return orjson.dumps(doc, option=orjson.OPT_SERIALIZE_NUMPY)
    return json.dumps(doc, separators=(",", ":"), default=np.ndarray.tolist).encode()


def _target(tm: TargetModes) -> dict:
    return {"omega": _arr(tm.omega), "shapes": _arr(tm.shapes), "mass": _arr(tm.mass),
            "jacobian": _arr(tm.jacobian)}


def _move(seg: MoveSegment) -> dict:
    move = seg.move
    p, req = move.profile, move.request
    return {"kind": "move", "t0": float(seg.t0), "target": _target(seg.target),
            "backend": move.backend, "status": move.status,
            "solve_time_s": float(move.solve_time_s),
            "current_q": _arr(req.current_q), "target_q": _arr(req.target_q),
            "options": req.options.to_dict(), "knots": _arr(p.knots), "q": _arr(p.q),
            "qd": _arr(p.qd), "qdd": _arr(p.qdd), "jerk": _arr(p.jerk),
            "current_state": _arr(req.current_state),
            "departure_state": None if seg.departure_state is None else _arr(seg.departure_state),
            # the arrival under the model of record: decoding need not integrate the move again
            "arrival_state": _arr(move.residual.state),
            "arrival_transition": _arr(move.residual.transition)}


def _dwell(seg: DwellSegment) -> dict:
    return {"kind": "dwell", "t0": float(seg.t0), "target": _target(seg.target),
            "hole": int(seg.hole),
            "q": _arr(seg.q), "e": _arr(seg.e), "gun": seg.gun.to_dict(),
            "settle_s": float(seg.settle_s)}


def encode_trajectory(traj: PlanTrajectory, limits: Limits) -> bytes:
    """`traj` as compressed JSON of its segments (`limits`: those its moves were timed to)."""
    segments = []
    for seg in traj.segments:
        if isinstance(seg, MoveSegment):
            segments.append(_move(seg))
        elif isinstance(seg, DwellSegment):
            segments.append(_dwell(seg))
        else:
            raise TypeError(f"cannot store a trajectory segment of type {type(seg).__name__}")
    doc = {"format": TRAJECTORY_FORMAT, "robot": traj.robot.to_dict(),
           "limits": limits.to_dict(), "zeta": float(traj.zeta), "segments": segments}
    return zlib.compress(_json_bytes(doc), level=1)


def _robot(d: dict) -> RobotModel:
    d = dict(d)
    d["limits"] = Limits(**d["limits"])
    return RobotModel(**d)


def _tm(d: dict) -> TargetModes:
    return TargetModes(*(np.array(d[k]) for k in ("omega", "shapes", "mass", "jacobian")))


def _arrival(req: MoveRequest, profile: Profile, d: dict) -> Arrival:
    """A stored move's arrival: from its stored state (the same numbers as `residual_of`, a
    fifth of its time: a 5000-hole plan's first download waited ~10 s for it), or, for a
    plan stored before the state was, integrated again."""
    if "arrival_state" not in d:
        return residual_of(req, profile)
    return arrival_from_state(fast_target_modes(req.robot, req.target_q), req.options.zeta,
                              d["arrival_state"], np.array(d["arrival_transition"]))


def decode_trajectory(data: bytes) -> PlanTrajectory:
    """The `PlanTrajectory` that `encode_trajectory` stored."""
    raw = zlib.decompress(data)
    try:
        doc = orjson.loads(raw)  # half the json module's time (a 500-hole plan: 0.16 s)
    except orjson.JSONDecodeError:  # strict JSON only: the json module wrote NaN, Infinity
        doc = json.loads(raw)
    if doc.get("format") != TRAJECTORY_FORMAT:
        raise ValueError(f"unknown stored trajectory format {doc.get('format')!r}")
    robot = _robot(doc["robot"])
    limits = Limits(**doc["limits"])
    segments: list = []
    for d in doc["segments"]:
        if d["kind"] == "move":
            req = MoveRequest(robot, d["current_q"], d["target_q"], limits,
                              MoveOptions(**{k: float(v) for k, v in d["options"].items()}),
                              current_state=d.get("current_state"))
            profile = Profile(*(np.array(d[k], dtype=float).reshape(-1, 3) if k != "knots"
                                else np.array(d[k], dtype=float)
                                for k in ("knots", "q", "qd", "qdd", "jerk")))
            move = Move(request=req, profile=profile, backend=d["backend"], status=d["status"],
                        residual=_arrival(req, profile, d), solve_time_s=d["solve_time_s"])
            dep = d.get("departure_state")
            segments.append(MoveSegment(t0=d["t0"], move=move, target=_tm(d["target"]),
                                        departure_state=None if dep is None else np.array(dep)))
        else:
            gun = dict(d["gun"])
            segments.append(DwellSegment(t0=d["t0"], hole=d["hole"], q=np.array(d["q"]),
                                         e=np.array(d["e"]), gun=Gun(**gun),
                                         settle_s=d["settle_s"], target=_tm(d["target"])))
    return PlanTrajectory(robot=robot, segments=tuple(segments), zeta=doc["zeta"])
