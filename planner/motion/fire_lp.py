"""Fire sooner: a finer move, by linear programming, for an OCP move that waits for a ringing.

A mode near the blow rate's harmonics (mode 3 on the flat example, ~60 Hz) rings up during the
blows, and cancelling it needs jerk that switches within a quarter of its period: the NLP's 16
intervals of a 0.15 s move are 9 ms long against a 17 ms period, so the OCP waits the mode out
instead. `bench/fire_bound.py` measured what a finer grid allows: on the flat example's first
12 legs any move of 48 intervals could fire 27 % sooner (T + tau) than the 16-interval OCP,
which is within 4 % of the best 16-interval move; the NLP itself does not get there with
more intervals (32 or 48: slower ready times, 8-20x the solve time, measured).

At a fixed move time T the arrival modal state z is linear in the knot accelerations, and the
residual tip amplitude a fixed wait tau after arrival, sum_i c_i e^{-sigma_i tau} |z_i| / w_di,
is convex in them: with |z| bounded by 16 of its projections, "the least such amplitude of any
move within the jerk, acceleration and velocity limits, at rest on target at T" is a linear
program (HiGHS). Over a coarse grid of T (from ruckig's time up to the OCP's T + tau), then a
fine one around the best, each LP is solved at the weights of the wait the last one needed
(twice on the fine grid); then the LP's modes are taken along its best move and its arrival
model corrected to that move's exact arrival (one model round, as the NLP's). The move with
the earliest first blow under the model of record (`residual_of`, the modes following q(t))
replaces the OCP's if it fires sooner and passes the validator. Torque enters lazily: after
the validator refuses a move for torque, the LP takes the torque at the knots and midpoints
linearised about that move (M(q) qdd + b(q, qd), `MoveProblem.linearization`) and searches
again near its time. On the flat example (`python bench/cycle.py --patterns flat --methods
ocp`) this took the cycle from 1.151x to 1.093x the floor and the settling from 10.9 % to
0.7 % of it; 32 intervals gave 1.103x, 48 without the torque rows 1.100x.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

import highspy
import numpy as np

from dynamics.errors import LimitViolation
from planner.motion.base import finish
from planner.motion.move import Move, Profile, residual_of
from planner.motion.ruckig_backend import ruckig_profile

logger = logging.getLogger(__name__)

FINE_INTERVALS = 48  # the LP's grid (bench/fire_bound.py: 48 ~ 96, 32 5 % behind, 16 far)
T_STEP = 0.04  # [x ruckig's time] the fine grid of move times
COARSE = 3  # the coarse grid's step, in fine steps
FINE = 1  # fine steps either side of the coarse grid's best
COARSE_POINTS = 12  # the most move times on the coarse grid
DIRECTIONS = 16  # projections bounding each |z_i| (conservative by 1 - cos(pi / 16) = 2 %)
TORQUE_MARGIN = 0.03  # the LP's linearised torque rows sit this far (relative) inside
MIN_WAIT_S = 0.05  # [s] below this wait the LPs' cost outweighs what they save (bench/cycle.py)
ACC_SLACK = 1e-9  # the acceleration rows join an LP whose move exceeds the limit by more
PASSES = 2  # LPs per move time (each at the weights of the wait the last one needed)
_COLWISE, _MINIMIZE = int(highspy.MatrixFormat.kColwise), int(highspy.ObjSense.kMinimize)


def _lp_matrices(problem, t_scaled: float, lin=None, acceleration: bool = False):
    """The LP's constraint rows over x = (d (3 n,), t_i (3,)) at T~, d the knot accelerations'
    differences (the jerk times h, joints interleaved: a~_k = sum_{m < k} d_m), each row
    two-sided (lower <= row @ x <= upper; HiGHS keeps one row for both sides): the velocity
    and modal projections (and, with `lin`, the torque linearised about a previous move:
    `MoveProblem.linearization`; with `acceleration`, the acceleration limits), then the
    arrival as equalities -> (rows, lower, upper). The jerk limits are d's bounds
    (`_solve`), not rows: with the knot accelerations as the unknowns they were 144 rows of
    the ~200, nearly all active, and the simplex basis is the rows' size."""
    n = problem.n
    nv = 3 * (n - 1)
    h = t_scaled / n
    gain, carried = problem.modal_map(np.array([t_scaled]))
    gain, carried = gain[0], carried[0]  # (nv, 3), (3,) complex
    rows, lo, hi = [], [], []

    def add(block, upper, lower=None):  # block over (a~, t); lower None: -upper <= row <= upper
        rows.append(block)
        hi.append(upper)
        lo.append(-upper if lower is None else lower)

    # velocity at the knots, qd~_k = h (S_{k-1} + a_k / 2), where the limit can be reached
    v = problem.request.limits.velocity * problem.t_ref / problem.scale
    cum = np.tril(np.ones((n - 1, n - 1)), -1) + 0.5 * np.eye(n - 1)
    for j in range(3 if problem.velocity else 0):
        vel = np.zeros((n - 1, nv + 3))
        vel[:, j:nv:3] = h * cum
        add(vel, np.full(n - 1, v[j]))
    if acceleration:
        acc = np.zeros((nv, nv + 3))
        acc[np.arange(nv), np.arange(nv)] = 1.0
        add(acc, np.tile(problem.request.limits.acceleration * problem.a_scale, n - 1))
    u = np.exp(-2j * np.pi * np.arange(DIRECTIONS) / DIRECTIONS)
    cos = math.cos(math.pi / DIRECTIONS)
    for i in range(3):  # Re(u z_i) <= t_i cos(pi / 16) for every u: |z_i| <= t_i
        proj = np.zeros((DIRECTIONS, nv + 3))
        proj[:, :nv] = (u[:, None] * gain[None, :, i]).real
        proj[:, nv + i] = -cos
        add(proj, -(u * carried[i]).real, np.full(DIRECTIONS, -highspy.kHighsInf))
    if lin is not None:  # tau_j = M_j qdd_j + b_j at the knots and midpoints, within the margin
        blk = lin.reshape(2 * n - 1, 12)
        cap = problem.request.limits.torque * (1.0 - TORQUE_MARGIN)
        pick = np.zeros((2 * n - 1, n - 1))  # a~ at the points (knots 1..n-1, midpoints)
        pick[np.arange(n - 1), np.arange(n - 1)] = 1.0
        mid = np.zeros((n, n - 1))
        mid[np.arange(n - 1), np.arange(n - 1)] = 0.5
        mid[np.arange(1, n), np.arange(n - 1)] += 0.5
        pick[n - 1 :] = mid
        to_qdd = problem.scale / problem.t_ref**2
        for j in range(3):
            tau = np.zeros((2 * n - 1, nv + 3))
            for c in range(3):  # row j of M_j times qdd
                tau[:, c:nv:3] = blk[:, 3 * j + c][:, None] * pick * to_qdd
            add(tau, cap[j] - blk[:, 9 + j], -cap[j] - blk[:, 9 + j])
    m = np.arange(1, n)
    eq = np.zeros((6, nv + 3))
    for j in range(3):
        eq[2 * j, j:nv:3] = 1.0
        eq[2 * j + 1, j:nv:3] = h**2 * (n - m)
    beq = np.zeros(6)
    beq[1::2] = problem.delta_scaled
    add(eq, beq, beq)
    over_a = np.vstack(rows)
    # a~_k = sum_{m < k} d_m: a row's weight on d_m is the sum of its weights on a~_k, k > m
    on_a = over_a[:, :nv].reshape(-1, n - 1, 3)
    on_d = np.cumsum(on_a[:, ::-1], axis=1)[:, ::-1].reshape(-1, nv)
    over_d = np.hstack([on_d, np.zeros((len(over_a), 3)), over_a[:, nv:]])  # d_{n-1}: no a~
    rest = np.zeros((3, 3 * n + 3))  # a~_n = 0: the d of each joint sum to zero
    for j in range(3):
        rest[j, j : 3 * n : 3] = 1.0
    return (np.vstack([over_d, rest]), np.concatenate([*lo, np.zeros(3)]),
            np.concatenate([*hi, np.zeros(3)]))


class _Lp:
    """One HiGHS instance per searched move (highspy; scipy's linprog cannot warm-start):
    each LP starts from the last one's basis -- the same rows at new weights, or a nearby
    move time's rows -- which took the simplex from ~260 iterations to ~110 (measured on the
    flat example's LPs, with the knot accelerations as the unknowns; ~51 with the jerk).
    `highspy._Highs` is the solver class itself: its `Highs` subclass prints a banner to the
    C stdout when built, which would corrupt the CLI's JSON output."""

    def __init__(self):
        self.highs = highspy._Highs()
        self.highs.setOptionValue("output_flag", False)
        self.highs.setOptionValue("presolve", "off")  # small dense rows: presolve costs more
        self.loaded = None  # the rows in the solver (held: identity is then safe)
        self.basis = None  # the last optimal basis and its shape

    def solve(self, rows, cost: np.ndarray, lower: np.ndarray, upper: np.ndarray):
        """x minimising cost @ x over lower <= x <= upper and rows = (a, a_lower, a_upper)
        (a_lower <= a x <= a_upper), or None when HiGHS finds no optimum."""
        h = self.highs
        if rows is not self.loaded:
            a = rows[0]  # 86 % nonzero: passed whole, column by column, zeros included
            # (scipy's sparse compression cost 0.3 ms an LP; the flat example's first 80 legs
            # gave the same moves bit for bit either way)
            m, n = a.shape
            h.passModel(n, m, m * n, _COLWISE, _MINIMIZE, 0.0, cost, lower, upper, rows[1],
                        rows[2], np.arange(0, m * n + 1, m, dtype=np.int32),
                        np.tile(np.arange(m, dtype=np.int32), n), a.T.ravel(),
                        np.zeros(n, dtype=np.int32))
            self.loaded = rows
            if self.basis is not None and self.basis[1] == a.shape:
                h.setBasis(self.basis[0])
        else:  # the same rows: HiGHS keeps its basis
            h.changeColsCost(cost.size, np.arange(cost.size, dtype=np.int32), cost)
        h.run()
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            self.loaded = None  # the next LP starts afresh
            return None
        self.basis = (h.getBasis(), (h.getNumRow(), h.getNumCol()))
        return np.asarray(h.getSolution().col_value)


def _solve(problem, t_scaled: float, weights: np.ndarray, cache: dict, lp: _Lp, lin=None):
    """Knot accelerations a~ (n-1, 3) minimising sum_i weights_i |z_i| at T~, or None (the
    LP's rows per T~ in cache). The acceleration limits join the rows only once an LP's
    move breaks them (5 of the flat example's 542 LPs): the other LPs are a quarter smaller."""
    n = problem.n
    kappa_h = np.tile(problem.kappa * (t_scaled / n), n)  # |d| <= kappa h: the jerk limits
    lower = np.r_[-kappa_h, np.zeros(3)]
    upper = np.r_[kappa_h, np.full(3, highspy.kHighsInf)]
    cost = np.r_[np.zeros(3 * n), weights]
    a_max = problem.request.limits.acceleration * problem.a_scale
    while True:
        if t_scaled not in cache:
            cache[t_scaled] = (_lp_matrices(problem, t_scaled, lin), False)
        rows, with_acc = cache[t_scaled]
        x = lp.solve(rows, cost, lower, upper)
        if x is None:
            return None
        a = np.cumsum(x[: 3 * n].reshape(n, 3), axis=0)[:-1]
        if with_acc or np.all(np.abs(a) <= a_max * (1.0 + ACC_SLACK)):
            return a
        cache[t_scaled] = (_lp_matrices(problem, t_scaled, lin, acceleration=True), True)


def _profile(problem, t_scaled: float, a: np.ndarray) -> Profile:
    from planner.motion.ocp_problem import integrate, project_terminal  # noqa: PLC0415

    h = t_scaled * problem.t_ref / problem.n
    qdd = np.vstack([np.zeros(3), a / problem.a_scale, np.zeros(3)])
    jerk = project_terminal(np.diff(qdd, axis=0) / h, h, problem.request.distance)
    return integrate(problem.q0, jerk, h)


def fire_sooner(backend, move: Move, started: float, warm: Profile | None = None,
                tm=None) -> Move:
    """`move` (an OCP move that waits before its first blow), or a finer LP move that fires
    sooner under the model of record and holds every limit (module docstring); warm: ruckig's
    time-optimal move for the request, tm: the target's modes, if the caller has them."""
    from planner.motion.ocp_problem import MoveProblem  # noqa: PLC0415 -- no import cycle

    req = move.request
    tol = req.options.settle_tolerance_m
    wait0 = move.settle_time(tol)
    if not (MIN_WAIT_S < wait0 < math.inf) or req.band is not None:
        return move
    lim = req.limits
    if warm is None:
        warm = ruckig_profile(req.current_q, req.target_q, lim.velocity, lim.acceleration,
                              lim.jerk)
    problem = MoveProblem(replace(backend, n_intervals=FINE_INTERVALS), req, warm, tm)
    tm, zeta = problem.tm, req.options.zeta
    wd = tm.omega * math.sqrt(1 - zeta**2)
    sigma = zeta * tm.omega
    fire0 = move.duration + wait0
    found: list = []
    rows: dict = {}  # T~ -> the LP's rows
    solved: dict = {}  # (T~, wait of the weights) -> the wait it needed: an LP solved once
    lp = _Lp()
    lin = None
    correction: list = []  # the model round's correct_to arguments, until an LP needs them

    def forget() -> None:
        """The LP's rows changed (its model corrected, or torque rows added)."""
        rows.clear()
        solved.clear()

    def fire_at(t_scaled: float, passes: int) -> float:
        """The earliest first blow [s] of the LP's moves at T~ (inf if none)."""
        wait, out, last = 0.0, math.inf, None  # last: this T~'s last (a~, its candidate)
        for _ in range(passes):
            if t_scaled * problem.t_ref >= min((c[0] for c in found), default=fire0):
                break  # no move of this time can fire sooner than one found
            key = (t_scaled, wait)
            if key not in solved:
                if correction:  # the model round, made when an LP first needs it
                    problem.correct_to(*correction.pop())
                a = _solve(problem, t_scaled, tm.mode_tip * np.exp(-sigma * wait) / wd, rows,
                           lp, lin)
                if a is None:
                    solved[key] = None
                    break
                if last is not None and np.array_equal(a, last[0]):
                    # the same vertex at the new weights: the same move and arrival, listed
                    # again as before, not computed again
                    _, needed, cand = last
                else:
                    prof = _profile(problem, t_scaled, a)
                    arrival = residual_of(req, prof, tm)  # kept: the model round and finish
                    needed = arrival.settle_time(tol)
                    cand = (prof.duration + needed, t_scaled, prof, arrival)
                last = (a, needed, cand)
                solved[key] = needed
                found.append(cand)
                out = min(out, cand[0])
            if solved[key] is None or solved[key] == wait:
                break  # the next pass would solve the same LP
            wait = solved[key]
        return out

    # coarse over the move times that could fire sooner, then fine around the best
    top = fire0 / problem.t_ref
    # the grids in steps of T_STEP of ruckig's time, or coarser: at most COARSE_POINTS coarse
    # move times (a 1e-9 rad move has a ruckig time of milliseconds and a wait of 0.1 s)
    step = max(T_STEP, (top - 1.0) / (COARSE * COARSE_POINTS))
    coarse, fires = [], []
    for t in np.arange(1.0 + step, top, COARSE * step):
        if t * problem.t_ref >= min(fires, default=fire0):
            break  # a longer move cannot fire sooner
        coarse.append(float(t))
        fires.append(fire_at(float(t), 1))
    if coarse and np.isfinite(min(fires)):
        t_best = coarse[int(np.argmin(fires))]
        for t in t_best + step * np.arange(-FINE, FINE + 1):
            if 1.0 < t < top:
                fire_at(float(t), PASSES)
    if found:  # one model round: the LP's modes along its best move, corrected to the exact
        fire, t_best, prof, arrival = min(found, key=lambda c: c[0])
        # (deferred: when the best already fires on arrival no LP follows, and the torque
        # stage's LPs are the next to need it)
        correction.append((prof, t_best, arrival.state[None]))
        forget()
        fire_at(t_best, PASSES)
    # the earliest firing that holds every limit (the validator's word), if sooner; after a
    # torque violation the LP takes the torque linearised about that move, near its time
    for stage in ("free", "torque"):
        torque_hit = None
        for fire, t_scaled, prof, arrival in sorted(found, key=lambda c: c[0])[:3]:
            if fire >= fire0:
                break
            try:
                return finish(req, prof, move.backend, "optimal_fine", started,
                              {**move.info, "fine_intervals": FINE_INTERVALS,
                               "fine_time_ratio": t_scaled, "coarse_fire_s": fire0,
                               "fine_torque_rows": stage == "torque"}, tm,
                              residual=arrival)
            except LimitViolation as exc:
                if torque_hit is None and any(v.kind == "torque"
                                              for v in exc.report.violations):
                    torque_hit = (t_scaled, prof)
        if stage == "torque" or torque_hit is None:
            break
        t_hit, prof_hit = torque_hit
        lin = problem.linearization(prof_hit)
        found.clear()
        forget()
        for t in t_hit + step * np.arange(-FINE, 2 * FINE + 1):
            if 1.0 < t < top:
                fire_at(float(t), PASSES)
    return move
