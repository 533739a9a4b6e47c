"""One plan's time-sampled trajectory: every channel of API.md, at any rate.

A plan is a sequence of segments on one clock: a move between holes (phase "move", hole -1),
then at each hole a dwell (phase "rivet", hole = its index in the order): the arm holds the
hole's configuration while any residual vibration of the move decays below the firing
tolerance and the gun's blow train runs. Channels:
  q, qd, qdd [rad, rad/s, rad/s^2]; tau_rigid = M qdd + H + G, tau_gravity = G,
  tau_impact = J^T e F(t) (zero while moving), tau_total = tau_rigid + tau_impact [N m];
  deflection [rad]: the flexible joints' lag, carried continuously from segment to segment --
  while moving, the model of record (modes following q(t), `dynamics.propagation`) from the
  state the move starts in; while riveting, the impact response plus the decaying residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dynamics.impact import Gun
from dynamics.kinematics import jacobian
from dynamics.propagation import motion_vibration
from dynamics.response import (
    TargetModes,
    free_vibration,
    impact_deflection_at,
    impact_end_state,
    target_modes,
)
from dynamics.rigid_body import gravity, inverse_dynamics
from dynamics.robot import RobotModel
from planner.errors import InvalidParameterError
from planner.motion.move import Profile
from planner.piece_table import PieceTable

JOINT_NAMES = ("j1", "j2", "j3")
MIN_RATE_HZ, MAX_RATE_HZ = 10.0, 1000.0
PHASES = ("move", "rivet")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A plan sampled on one clock; n samples, every array's first axis n.

    t : (n,) [s]; q, qd, qdd : (n, 3) [rad, rad/s, rad/s^2]; tau_rigid, tau_gravity,
    tau_impact, tau_total : (n, 3) [N m]; deflection : (n, 3) [rad];
    phase : (n,) str, "move" or "rivet"; hole : (n,) int, index into the order or -1
    rate_hz : float, [Hz]
    """

    rate_hz: float
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau_rigid: np.ndarray
    tau_gravity: np.ndarray
    tau_impact: np.ndarray
    tau_total: np.ndarray
    deflection: np.ndarray
    phase: np.ndarray
    hole: np.ndarray
    joint_names: tuple[str, ...] = JOINT_NAMES

    CHANNELS = (
        "q",
        "qd",
        "qdd",
        "tau_rigid",
        "tau_gravity",
        "tau_impact",
        "tau_total",
        "deflection",
    )

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True, eq=False)
class MoveSegment:
    """A move from rest to rest; `move` has .duration [s], .knots [s] and .evaluate(t) -> q, qd,
    qdd, jerk. departure_state : (6,) [rad, rad/s] -- (d, d') the move truly starts in (what
    the plan carried here; the deflection channel starts from the state the previous segment
    ends in, which is the same)."""

    t0: float
    move: object
    target: TargetModes
    departure_state: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return float(self.move.duration)


@dataclass(frozen=True, eq=False)
class DwellSegment:
    """The arm holds q at hole `hole`: wait `settle_s`, then the gun's blow train along e.

    q : (3,) [rad]; e : (3,) unit push direction; gun : Gun
    """

    t0: float
    hole: int
    q: np.ndarray
    e: np.ndarray
    gun: Gun
    settle_s: float
    target: TargetModes

    @property
    def fire_s(self) -> float:
        """Clock time of the first blow, [s]."""
        return self.t0 + self.settle_s

    @property
    def duration(self) -> float:
        return self.settle_s + self.gun.duration_s


def check_rate(rate_hz) -> float:
    if (
        isinstance(rate_hz, bool)
        or not isinstance(rate_hz, int | float)
        or not (MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ)
    ):
        raise InvalidParameterError(
            f"rate_hz must be in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}], got {rate_hz!r}",
            [{"field": "rate_hz", "value": rate_hz}],
        )
    return float(rate_hz)


def _joint_to_modal(tm: TargetModes, delta, delta_dot):
    p = tm.participation  # Phi^T M: eta = Phi^T M delta for mass-normalised modes
    return p @ delta, p @ delta_dot


@dataclass(frozen=True, eq=False)
class PlanTrajectory:
    """The segments of a plan; `sample(rate_hz)` gives the Trajectory value.

    zeta : float -- modal damping of the deflection channel
    """

    robot: RobotModel
    segments: tuple
    zeta: float

    @property
    def duration(self) -> float:
        if not self.segments:
            return 0.0
        last = self.segments[-1]
        return last.t0 + last.duration

    @property
    def breakpoints(self) -> np.ndarray:
        """Every segment boundary and every move's breakpoints on the plan's clock, [s]."""
        table = self.piece_table
        if table is not None:
            return table.breakpoints(self.duration)
        pts = [np.array([0.0, self.duration])]
        for seg in self.segments:
            pts.append(np.array([seg.t0, seg.t0 + seg.duration]))
            if isinstance(seg, MoveSegment) and getattr(seg.move, "knots", None) is not None:
                pts.append(seg.t0 + np.asarray(seg.move.knots))
        return np.unique(np.concatenate(pts))

    @cached_property
    def piece_table(self) -> PieceTable | None:
        """The segments as one table of pieces (`planner.piece_table`), when every move has
        a Profile (a plan's moves do); else evaluation goes segment by segment."""
        profiles = []
        for seg in self.segments:
            prof = getattr(seg.move, "profile", None) if isinstance(seg, MoveSegment) else None
            if isinstance(seg, MoveSegment) and not isinstance(prof, Profile):
                return None
            profiles.append(prof)
        return PieceTable.of(self.segments, profiles)

    @property
    def static_intervals(self) -> np.ndarray:
        """The dwells' spans on the plan's clock, shape (k, 2), [s]: the arm stands still at
        the hole's pose there (the validator's `static_intervals`)."""
        spans = [(s.t0, s.t0 + s.duration) for s in self.segments if isinstance(s, DwellSegment)]
        return np.array(spans, dtype=float).reshape(-1, 2)

    def _evaluate(self, t, left: bool):
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        order = np.argsort(t, kind="stable")
        ts = t[order]
        table = self.piece_table
        starts = table.starts if table is not None else np.array([s.t0 for s in self.segments])
        # each segment owns a contiguous run of the sorted times
        edges = np.searchsorted(ts, starts, side="right" if left else "left")
        edges = np.r_[0, edges[1:], ts.size]
        if table is not None and self.segments:
            seg = np.repeat(np.arange(len(self.segments)), np.diff(edges))
            out = [np.empty((t.size, 3)) for _ in range(4)]
            for o, v in zip(out, table.evaluate(ts, seg, left), strict=True):
                o[order] = v
            return tuple(out)
        return self._evaluate_each(t, order, ts, edges, left)

    def _evaluate_each(self, t, order, ts, edges, left: bool):
        """`_evaluate` segment by segment, each by its move's own evaluate."""
        out = [np.zeros((t.size, 3)) for _ in range(4)]
        for k, seg in enumerate(self.segments):
            lo, hi = edges[k], edges[k + 1]
            if hi <= lo:
                continue
            idx = order[lo:hi]
            if isinstance(seg, MoveSegment):
                fn = seg.move.evaluate
                if left and hasattr(seg.move, "profile"):
                    fn = seg.move.profile.evaluate_left
                for o, v in zip(out, fn(ts[lo:hi] - seg.t0), strict=True):
                    o[idx] = v
            else:
                out[0][idx] = seg.q
        return tuple(out)

    def evaluate(self, t):
        """q, qd, qdd, jerk at plan times t (m,), [s]; each (m, 3) (right limits)."""
        return self._evaluate(t, left=False)

    def evaluate_left(self, t):
        """Like `evaluate`, with left limits at breakpoints."""
        return self._evaluate(t, left=True)

    def _riveting(self, t, edges, tau_imp, lo: int = 0):
        """The blow trains' share of every rivet sample, batched over the dwells.

        t : the window's sample times; edges : (m + 1,) -- segment lo + i owns the samples
        edges[i]:edges[i + 1] of the window
        -> (impact deflection (n, 3) [rad] at every sample (zero outside the blows), and per
        segment index the deflection and its rate when the dwell ends); fills tau_imp.
        """
        d_imp = np.zeros((t.size, 3))
        hi = lo + len(edges) - 1
        dwells = [k for k in range(lo, hi) if isinstance(self.segments[k], DwellSegment)]
        if not dwells:
            return d_imp, ({}, {})
        gun = self.segments[dwells[0]].gun
        qs = np.array([self.segments[k].q for k in dwells])
        es = np.array([self.segments[k].e for k in dwells])
        rows, idx, blow_t = [], [], []
        for i, k in enumerate(dwells):
            seg = self.segments[k]
            sel = np.arange(edges[k - lo], edges[k - lo + 1])
            bt = t[sel] - seg.fire_s
            fire = bt >= 0
            rows.append(sel[fire])
            idx.append(np.full(int(fire.sum()), i))
            blow_t.append(bt[fire])
        rows, idx, blow_t = (np.concatenate(a) for a in (rows, idx, blow_t))
        if rows.size:
            d_imp[rows] = impact_deflection_at(self.robot, qs, gun, es, blow_t, idx)
            load = np.einsum("nji,nj->ni", jacobian(self.robot, qs), es)  # J^T e per dwell
            tau_imp[rows] = gun.force(blow_t)[:, None] * load[idx]
        ends = impact_end_state(self.robot, qs, gun, es)
        return d_imp, ({k: ends[0][i] for i, k in enumerate(dwells)},
                       {k: ends[1][i] for i, k in enumerate(dwells)})

    def n_samples(self, rate_hz: float) -> int:
        """How many rows `sample(rate_hz)` has (0 to the end inclusive)."""
        rate_hz = check_rate(rate_hz)
        total = self.duration
        n = int(math.floor(total * rate_hz + 1e-9)) + 1
        return n + (1 if (n - 1) / rate_hz < total - 1e-12 else 0)

    def _times(self, rate_hz: float, i0: int, i1: int) -> np.ndarray:
        """Rows i0:i1 of the sample times: i / rate_hz, the last one the end itself."""
        total = self.duration
        n = int(math.floor(total * rate_hz + 1e-9)) + 1
        t = np.arange(i0, min(i1, n)) / rate_hz
        if i1 > n:  # the appended end sample
            t = np.append(t, total)
        return t

    def _first_row(self, t0: float, rate_hz: float, n_total: int) -> int:
        """The first row whose time is >= t0 (np.searchsorted(t, t0, "left") without t)."""
        i = max(0, int(math.ceil(t0 * rate_hz)))
        while i > 0 and (i - 1) / rate_hz >= t0:
            i -= 1
        while i < n_total and self._times(rate_hz, i, i + 1)[0] < t0:
            i += 1
        return min(i, n_total)

    def sample(self, rate_hz: float = 250.0) -> Trajectory:
        """Every channel at `rate_hz` (10 to 1000 Hz), from 0 to the end inclusive."""
        parts = list(self.iter_sample(rate_hz, max_rows=None))
        if len(parts) == 1:
            return parts[0]
        return Trajectory(rate_hz=parts[0].rate_hz, joint_names=parts[0].joint_names,
                          **{f: np.concatenate([getattr(p, f) for p in parts])
                             for f in ("t", *Trajectory.CHANNELS, "phase", "hole")})

    def iter_sample(self, rate_hz: float = 250.0, max_rows: int | None = 65536):
        """`sample(rate_hz)` in consecutive pieces of whole segments, each of about
        `max_rows` rows (at least one segment; None: one piece): the memory of a download
        does not grow with the plan's length. The pieces joined are `sample(rate_hz)`."""
        rate_hz = check_rate(rate_hz)
        n_total = self.n_samples(rate_hz)
        m = len(self.segments)
        first = [0] + [self._first_row(s.t0, rate_hz, n_total) for s in self.segments[1:]]
        bounds = np.array(first + [n_total])
        state = (np.zeros(3), np.zeros(3))
        lo = 0
        while lo < m:
            hi = lo + 1
            if max_rows is None:
                hi = m
            else:
                while hi < m and bounds[hi + 1] - bounds[lo] <= max_rows:
                    hi += 1
            rows = int(bounds[hi] - bounds[lo])
            if (max_rows is not None and hi == lo + 1 and rows > max_rows
                    and isinstance(self.segments[lo], DwellSegment)):
                # a long dwell in pieces: each from the state at the dwell's start
                end = state
                for r0 in range(int(bounds[lo]), int(bounds[hi]), max_rows):
                    r1 = min(r0 + max_rows, int(bounds[hi]))
                    piece, end = self._window(rate_hz, lo, hi, bounds, state, (r0, r1))
                    yield piece
                state = end
            else:
                piece, state = self._window(rate_hz, lo, hi, bounds, state)
                yield piece
            lo = hi

    def _window(self, rate_hz, lo, hi, bounds, state, rows=None):
        """Rows bounds[lo]:bounds[hi] (segments lo:hi), or rows[0]:rows[1] of the one segment
        lo, starting from the carried joint deflection `state` at the segment's start;
        -> (Trajectory piece, the state at the end of segment hi - 1)."""
        if rows is not None:
            bounds = np.array(bounds, copy=True)
            bounds[lo], bounds[hi] = rows
        t = self._times(rate_hz, int(bounds[lo]), int(bounds[hi]))
        q, qd, qdd = (np.zeros((t.size, 3)) for _ in range(3))
        tau_imp, defl = np.zeros((t.size, 3)), np.zeros((t.size, 3))
        phase = np.full(t.size, "move", dtype=object)
        hole = np.full(t.size, -1, dtype=int)
        edges = bounds[lo:hi + 1] - bounds[lo]
        d_imp, dwell_end = self._riveting(t, edges, tau_imp, lo)
        state_d, state_dd = state
        for k in range(lo, hi):
            seg = self.segments[k]
            sel = np.arange(edges[k - lo], edges[k - lo + 1])
            tt = t[sel] - seg.t0
            # carry the joints' deflection across the boundary into this segment's modes
            eta0, etad0 = _joint_to_modal(seg.target, state_d, state_dd)
            tm = seg.target
            sigma, wd = self.zeta * tm.omega, tm.omega * math.sqrt(1 - self.zeta**2)
            if isinstance(seg, MoveSegment):
                q[sel], qd[sel], qdd[sel], _ = seg.move.evaluate(tt)
                # the model of record: modes following q(t) (dynamics.propagation)
                vib = motion_vibration(self.robot, self.zeta, seg.move,
                                       np.r_[state_d, state_dd])
                defl[sel] = vib.at(tt)[:, :3]
                state_d, state_dd = vib.final[:3], vib.final[3:]
            else:
                q[sel] = seg.q
                phase[sel] = "rivet"
                hole[sel] = seg.hole
                fx, _ = free_vibration(eta0, etad0, tm.omega, sigma, wd, tt[:, None])
                defl[sel] = fx @ tm.shapes.T + d_imp[sel]
                # state at the segment's end: free decay plus the impact ringing
                ex, ev = free_vibration(eta0, etad0, tm.omega, sigma, wd, seg.duration)
                state_d = ex @ tm.shapes.T + dwell_end[0][k]
                state_dd = ev @ tm.shapes.T + dwell_end[1][k]
        tau_rigid = inverse_dynamics(self.robot, q, qd, qdd)
        piece = Trajectory(
            rate_hz=rate_hz,
            t=t,
            q=q,
            qd=qd,
            qdd=qdd,
            tau_rigid=tau_rigid,
            tau_gravity=gravity(self.robot, q),
            tau_impact=tau_imp,
            tau_total=tau_rigid + tau_imp,
            deflection=defl,
            phase=phase.astype(str),
            hole=hole,
        )
        return piece, (state_d, state_dd)


def dwell_target(robot: RobotModel, q) -> TargetModes:
    """Modes at a hole's configuration q (3,) [rad]."""
    return target_modes(robot, q)
