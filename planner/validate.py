"""An independent check of a move or trajectory against every limit.

The checker samples densely (a uniform grid of at most `max_step_s` plus every breakpoint the
trajectory declares and the velocity extremum inside every segment), never at a solver's nodes
only, and reports:

- velocity, acceleration and jerk beyond the limits;
- rigid-body torque beyond the limits, from the numpy Newton-Euler `inverse_dynamics` (not the
  CasADi Lagrangian the OCP uses);
- positions outside the joint range;
- discontinuities of q, qd, qdd at breakpoints (jerk may jump: it is piecewise constant);
- start and end errors: the move must start at rest at `current_q` and arrive at rest at
  `target_q`;
- non-finite values.

A value counts as a violation when it exceeds its limit by more than `rtol` relative. Consecutive
violating samples of one kind and joint are reported as one `Violation` (its worst value and the
time span). `check_move` raises `planner.errors.LimitViolation` carrying the move's replayable
request JSON.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from dynamics.rigid_body import inverse_dynamics
from dynamics.robot import Limits, RobotModel
from planner.budget import check_grid
from planner.errors import LimitViolation

logger = logging.getLogger(__name__)

RTOL = 1e-9
MAX_STEP_S = 1e-3  # [s] uniform sampling step at most
MIN_SAMPLES = 401
REFINE_ABOVE = 0.9  # torque peaks above this fraction of the limit are refined between samples
REFINE_POINTS, REFINE_ROUNDS = 65, 3  # per peak and round: the bracket shrinks 32x a round
KINDS = (
    "velocity",
    "acceleration",
    "jerk",
    "torque",
    "position",
    "discontinuity",
    "start",
    "end",
    "nonfinite",
)


class Trajectory(Protocol):
    """What the validator needs: a duration [s] and exact evaluation at any time.

    evaluate(t (m,)) -> q, qd, qdd, jerk, each (m, 3). Optional attributes: `breakpoints` (the
    times where the polynomial pieces meet, [s]), `evaluate_left` (left limits there) and
    `static_intervals` ((k, 2) sorted, disjoint [start, end] spans [s] in which the arm stands
    still at one pose: there the grid is thinned to the span's ends and midpoint, every sample
    of a constant state being the same check).
    """

    @property
    def duration(self) -> float: ...

    def evaluate(self, t): ...


@dataclass(frozen=True)
class Violation:
    """One run of consecutive violating samples.

    kind : str -- one of KINDS; quantity : str -- "q", "qd", "qdd", "jerk" or "tau"
    joint : int -- 0-based joint index (-1 when not per joint)
    time_s : float, [s] -- where the worst value is; t_first_s, t_last_s : the run's span
    value : float -- the worst value (signed; for discontinuities and start/end, the error)
    limit : float -- the limit (or the tolerance) it broke
    """

    kind: str
    quantity: str
    joint: int
    time_s: float
    t_first_s: float
    t_last_s: float
    value: float
    limit: float

    @property
    def excess(self) -> float:
        """|value| / limit - 1 (inf when the limit is 0 or the value not finite)."""
        if not math.isfinite(self.value) or self.limit <= 0:
            return math.inf
        return abs(self.value) / self.limit - 1.0

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["value"] = self.value if math.isfinite(self.value) else str(self.value)
        return d

    def __str__(self) -> str:
        return (
            f"{self.kind} {self.quantity}[{self.joint}] = {self.value:.6g} vs {self.limit:.6g} "
            f"at t = {self.time_s:.6g} s"
        )


@dataclass(frozen=True)
class ValidationReport:
    """What the validator found.

    violations : tuple of Violation -- empty when every check passed
    n_samples : int -- how many times were sampled
    peak_ratio : dict str -> float -- max |x| / limit over the samples, for velocity,
        acceleration, jerk and torque (1.0 is exactly at the limit)
    """

    violations: tuple[Violation, ...]
    n_samples: int
    peak_ratio: dict[str, float]

    @property
    def ok(self) -> bool:
        return not self.violations

    def worst(self) -> Violation | None:
        return max(self.violations, key=lambda v: v.excess, default=None)

    def message(self) -> str:
        if self.ok:
            return "no violation"
        shown = "; ".join(str(v) for v in self.violations[:5])
        more = len(self.violations) - 5
        return shown + (f" (and {more} more)" if more > 0 else "")


def sample_times(
    traj: Trajectory, max_step_s: float = MAX_STEP_S, min_samples: int = MIN_SAMPLES
) -> np.ndarray:
    """Dense sample times, shape (m,), [s]: a uniform grid, the breakpoints, segment midpoints
    and the velocity extremum of every joint inside every segment (where qdd crosses zero)."""
    duration = float(traj.duration)
    if not math.isfinite(duration) or duration < 0:
        return np.zeros(1)
    if duration == 0:
        return np.zeros(1)
    n = max(min_samples, int(math.ceil(duration / max_step_s)) + 1)
    check_grid("validation", n)  # planner.budget: a hard cap before the grid is allocated
    grid = np.linspace(0.0, duration, n)
    static = getattr(traj, "static_intervals", None)
    extra = []
    if static is not None and len(static):
        span = np.asarray(static, dtype=float).reshape(-1, 2)
        k = np.maximum(np.searchsorted(span[:, 0], grid, side="right") - 1, 0)
        grid = grid[~((grid > span[k, 0]) & (grid < span[k, 1]))]
        extra = [span.ravel(), span.mean(axis=1)]
    parts = [grid, *extra]
    knots = getattr(traj, "breakpoints", None)
    if knots is not None and len(knots) >= 2:
        knots = np.asarray(knots, dtype=float)
        parts += [knots, 0.5 * (knots[:-1] + knots[1:])]
        _, _, qdd, jerk = traj.evaluate(knots[:-1])
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.where(jerk != 0, -qdd / jerk, -1.0)
        h = np.diff(knots)[:, None]
        inside = (tau > 0) & (tau < h)
        parts.append((knots[:-1, None] + tau)[inside])
    t = np.unique(np.concatenate(parts))
    return t[(t >= 0) & (t <= duration)]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the True runs of a 1-d mask."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def _limit_violations(kind, quantity, t, values, limit, rtol, out, ratios):
    """Append one Violation per run of |values[:, j]| > limit[j] (1 + rtol)."""
    limit = np.broadcast_to(np.asarray(limit, dtype=float), (values.shape[1],))
    ratio = np.abs(values) / limit
    ratios[kind] = max(ratios.get(kind, 0.0), float(np.nanmax(ratio, initial=0.0)))
    for j in range(values.shape[1]):
        for a, b in _runs(ratio[:, j] > 1.0 + rtol):
            k = a + int(np.argmax(ratio[a:b, j]))
            out.append(
                Violation(
                    kind,
                    quantity,
                    j,
                    float(t[k]),
                    float(t[a]),
                    float(t[b - 1]),
                    float(values[k, j]),
                    float(limit[j]),
                )
            )


def validate_trajectory(
    traj: Trajectory,
    robot: RobotModel,
    limits: Limits | None = None,
    current_q=None,
    target_q=None,
    rtol: float = RTOL,
    max_step_s: float = MAX_STEP_S,
    min_samples: int = MIN_SAMPLES,
) -> ValidationReport:
    """Check a trajectory against every limit (see the module docstring).

    traj : Trajectory -- duration [s], evaluate(t) -> q [rad], qd [rad/s], qdd [rad/s^2],
        jerk [rad/s^3], each (m, 3)
    robot : RobotModel -- dynamics (torque) and joint range
    limits : Limits -- default robot.limits
    current_q, target_q : ndarray, shape (3,), [rad], or None -- expected start and end poses
        (the trajectory must start and end at rest there); None skips that pose check but still
        checks rest
    rtol : float -- relative slack before a value counts as a violation
    """
    limits = limits or robot.limits
    out: list[Violation] = []
    ratios: dict[str, float] = {}
    duration = float(traj.duration)
    if not (math.isfinite(duration) and duration >= 0):
        v = Violation("nonfinite", "t", -1, 0.0, 0.0, 0.0, duration, 0.0)
        return ValidationReport((v,), 0, ratios)
    t = sample_times(traj, max_step_s, min_samples)
    q, qd, qdd, jerk = (np.asarray(a, dtype=float) for a in traj.evaluate(t))
    finite = np.isfinite(q).all(1) & np.isfinite(qd).all(1) & np.isfinite(qdd).all(1)
    finite &= np.isfinite(jerk).all(1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        out.append(
            Violation(
                "nonfinite", "state", -1, float(t[k]), float(t[k]), float(t[k]), math.nan, 0.0
            )
        )
        return ValidationReport(tuple(out), t.size, ratios)
    _limit_violations("velocity", "qd", t, qd, limits.velocity, rtol, out, ratios)
    _limit_violations("acceleration", "qdd", t, qdd, limits.acceleration, rtol, out, ratios)
    _limit_violations("jerk", "jerk", t, jerk, limits.jerk, rtol, out, ratios)
    tau = inverse_dynamics(robot, q, qd, qdd)
    t_tau, tau = _refine_torque_peaks(traj, robot, t, tau, limits.torque)
    _limit_violations("torque", "tau", t_tau, tau, limits.torque, rtol, out, ratios)
    _position_violations(t, q, robot, rtol, out)
    _continuity_violations(traj, limits, rtol, out)
    _endpoint_violations(traj, limits, current_q, target_q, rtol, out)
    return ValidationReport(tuple(out), int(t.size), ratios)


def _refine_torque_peaks(traj, robot, t, tau, limit):
    """Add the exact torque peaks between samples: every local maximum of |tau_j| / limit_j
    above REFINE_ABOVE is searched between its neighbouring samples, where the torque is
    smooth: REFINE_POINTS points across the bracket, all peaks in one batch, then again across
    the best point's neighbours, REFINE_ROUNDS times (the bracket shrinks (REFINE_POINTS - 1)
    / 2 times a round: from 2 ms to a last spacing of ~30 ns, where a peak's value is off by
    ~f'' (30 ns)^2 / 2: 5e-13 of the limit for a curvature of 1e3 limits / s^2). Fewer, larger
    rounds: a round's Newton-Euler costs more per call than per point. -> (times, torques),
    sorted."""
    ratio = np.abs(tau) / np.asarray(limit, dtype=float)
    if t.size < 3:
        return t, tau
    inner = ratio[1:-1]
    peak = (inner >= ratio[:-2]) & (inner >= ratio[2:]) & (inner > REFINE_ABOVE)
    ks, js = np.nonzero(peak)
    if ks.size == 0:
        return t, tau
    ks = ks + 1
    lo, hi = t[ks - 1], t[ks + 1]
    frac = np.linspace(0.0, 1.0, REFINE_POINTS)
    rows = np.arange(ks.size)
    for _ in range(REFINE_ROUNDS):
        grid = lo[:, None] + (hi - lo)[:, None] * frac[None, :]  # (peaks, points)
        qq, vv, aa, _ = traj.evaluate(grid.ravel())
        signed = inverse_dynamics(robot, qq, vv, aa).reshape(ks.size, REFINE_POINTS, 3)
        best = np.argmax(np.abs(signed[rows, :, js]), axis=1)
        lo = grid[rows, np.maximum(best - 1, 0)]
        hi = grid[rows, np.minimum(best + 1, REFINE_POINTS - 1)]
    found = grid[rows, best]
    extra = signed[rows, best]  # the last round's torques there, all joints
    t_all = np.concatenate([t, found])
    order = np.argsort(t_all, kind="stable")
    return t_all[order], np.concatenate([tau, extra])[order]


def _position_violations(t, q, robot, rtol, out):
    span = robot.joint_max - robot.joint_min
    for j in range(3):
        for side, bad in (
            (robot.joint_max[j], q[:, j] > robot.joint_max[j] + rtol * span[j]),
            (robot.joint_min[j], q[:, j] < robot.joint_min[j] - rtol * span[j]),
        ):
            for a, b in _runs(bad):
                k = a + int(np.argmax(np.abs(q[a:b, j] - side)))
                out.append(
                    Violation(
                        "position",
                        "q",
                        j,
                        float(t[k]),
                        float(t[a]),
                        float(t[b - 1]),
                        float(q[k, j]),
                        float(side),
                    )
                )


def _tolerances(limits: Limits, rtol: float, q_scale: np.ndarray) -> dict[str, np.ndarray]:
    return {
        "q": rtol * np.maximum(1.0, np.abs(q_scale)),
        "qd": rtol * limits.velocity,
        "qdd": rtol * limits.acceleration,
    }


def _continuity_violations(traj, limits, rtol, out):
    knots = getattr(traj, "breakpoints", None)
    if knots is None or len(knots) < 3:
        return
    inner = np.asarray(knots, dtype=float)[1:-1]
    right = traj.evaluate(inner)
    left_fn = getattr(traj, "evaluate_left", None)
    if left_fn is not None:
        left = left_fn(inner)
        jumps = [right[i] - left[i] for i in range(3)]
    else:  # a tiny step either side; the expected change over it is removed
        d = 1e-9 * max(1.0, float(traj.duration))
        lo, hi = traj.evaluate(inner - d), traj.evaluate(inner + d)
        jumps = [hi[i] - lo[i] - d * (hi[i + 1] + lo[i + 1]) for i in range(3)]
    tol = _tolerances(limits, rtol, right[0])
    for name, jump in zip(("q", "qd", "qdd"), jumps, strict=True):
        bad = np.abs(jump) > tol[name]
        for k, j in zip(*np.nonzero(bad), strict=True):
            tk = float(inner[k])
            lim = float(np.broadcast_to(tol[name], jump.shape)[k, j])
            out.append(Violation("discontinuity", name, int(j), tk, tk, tk, float(jump[k, j]), lim))


def _endpoint_violations(traj, limits, current_q, target_q, rtol, out):
    duration = float(traj.duration)
    for kind, t_end, pose in (("start", 0.0, current_q), ("end", duration, target_q)):
        q, qd, qdd, _ = traj.evaluate(np.array([t_end]))
        expect_q = q[0] if pose is None else np.asarray(pose, dtype=float)
        tol = _tolerances(limits, rtol, expect_q)
        for name, got, want in (("q", q[0], expect_q), ("qd", qd[0], 0.0), ("qdd", qdd[0], 0.0)):
            err = np.asarray(got - want)
            for j in np.flatnonzero(np.abs(err) > tol[name]):
                out.append(
                    Violation(
                        kind, name, int(j), t_end, t_end, t_end, float(err[j]), float(tol[name][j])
                    )
                )


def validate_move(move, rtol: float = RTOL, max_step_s: float = MAX_STEP_S) -> ValidationReport:
    """`validate_trajectory` for a `Move`, with the robot, limits and poses of its request."""
    req = move.request
    return validate_trajectory(
        move, req.robot, req.limits, req.current_q, req.target_q, rtol=rtol, max_step_s=max_step_s
    )


def check_move(move, rtol: float = RTOL):
    """Return `move` if it passes `validate_move`, else raise LimitViolation.

    The error's details hold every violation and, last, {"request_json": ...}: the replayable
    inputs (`MoveRequest.from_json`).
    """
    report = validate_move(move, rtol=rtol)
    if report.ok:
        return move
    raise limit_violation(move.request, move.backend, report)


def limit_violation(request, backend: str, report: ValidationReport) -> LimitViolation:
    """A LimitViolation for `report` on `request` (logged with the replayable JSON, at INFO:
    the OCP's lazy stages catch most of these and go on; one that reaches a caller is reported
    there)."""
    text = request.to_json()
    logger.info("%s move breaks limits: %s; request %s", backend, report.message(), text)
    details = [v.to_dict() for v in report.violations] + [
        {"backend": backend, "request_json": text}
    ]
    err = LimitViolation(f"{backend} move breaks limits: {report.message()}", details)
    err.request_json = text
    err.report = report
    return err
