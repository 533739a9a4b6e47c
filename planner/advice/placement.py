"""Where to put the panel: candidate panel frames ranked by reach, vibration and cycle time.

Every candidate keeps the pattern's roll and pitch and takes a translation (x, y, z) and a yaw
from a `SearchRegion`. The rule, in this order:

1. every hole must be reachable: candidates that leave holes unreachable rank after all those
   that do not, fewest unreachable first;
2. then the objective, lower is better, every part of it reported:

       J = w_mean  * mean_peak  / suitable_max_m      (mean peak tip deflection, best branches)
         + w_worst * worst_peak / unsuitable_above_m   (worst peak tip deflection)
         + w_cycle * cycle_s    / blow_s               (cycle estimate over the blow trains alone)

   with the class thresholds of planner.suitability and blow_s = holes x one blow train.

The cycle estimate is the planner's cost model: the riveted holes (reachable, not unsuitable:
what a default plan keeps) take one blow train each (`Gun.duration_s`) and the moves between
them the time-optimal jerk-limited rest-to-rest time of planner.move_time, in an order of
planner.ordering; the confirmed candidates add the firing waits (`settle_estimate`: each
rivet's ringing decaying through the next move, the plan's own carry of the state, without
the move's own vibration or the OCP's cancelling of it). The screening's cycle leaves the waits
out. Neither holds the torque limits' slowing: a full `planner.plan` reports the planned
cycle.

Screening, batched over candidates, holes and branches: IK of every hole of every candidate,
the usable branches (planner.suitability.usable_mask), the vibration map's peak tip deflection
of each (planner.suitability.map_peak_tip; where the map does not apply -- another gun, or a
push direction that is not horizontal -- the exact response instead, about 85 us per branch),
the least per hole (without the map at most MAX_EXACT_POINTS holes x candidates, else 413);
the cycle over one sequence: the order `order_holes` finds at the best candidate by vibration,
timed at every candidate with its near-equal branches by planner.ordering's branch rule (the
Viterbi of its stage 2, batched over candidates).

Confirmation: the first `n_confirm` candidates of the screening, and the pattern's own frame,
are judged again as a plan judges them: `assess_holes` (every usable branch by the exact
response, as POST /v1/suitability answers) and `order_holes` over their near-equal branches
(the TSP of the plan, with the plan's time budget). The confirmed candidates are ranked again
by the same rule; the best of them is the answer.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from dynamics.kinematics import ik_all
from dynamics.response import (
    free_vibration,
    impact_end_state,
    impact_response,
    residual_from_state,
    target_modes_batch,
)
from dynamics.robot import Limits, RobotModel
from planner.advice.region import SearchRegion
from planner.errors import InvalidParameterError, TooLargeError
from planner.move_time import move_time
from planner.ordering import order_holes, plan_budget_s
from planner.pattern import HolePattern, PanelFrame
from planner.request import SETTLE_TOLERANCE_M
from planner.suitability import (
    CLASSES,
    Thresholds,
    assess_holes,
    map_applies,
    map_peak_tip,
    usable_mask,
)

logger = logging.getLogger(__name__)

DEFAULT_CONFIRM = 5
MAX_CONFIRM = 50
CHUNK_POINTS = 60_000  # holes x candidates per screening block (4 branches each)
MAX_EXACT_POINTS = 5_000  # holes x candidates screened without the map (4 exact responses each)
RULE = (
    "every hole must be reachable (candidates with unreachable holes rank after the others, "
    "fewest first), then the objective J = w_mean mean_peak / suitable_max_m + w_worst "
    "worst_peak / unsuitable_above_m + w_cycle cycle_estimate_s / blow_trains_s, lower first"
)


@dataclass(frozen=True)
class PlacementWeights:
    """Weights of the objective's parts (dimensionless, >= 0, not all 0)."""

    mean_peak: float = 1.0
    worst_peak: float = 1.0
    cycle: float = 1.0

    def __post_init__(self):
        vals = (self.mean_peak, self.worst_peak, self.cycle)
        if not all(isinstance(v, int | float) and math.isfinite(v) and v >= 0 for v in vals) \
                or sum(vals) == 0:
            raise InvalidParameterError(
                f"weights must be finite, >= 0 and not all 0, got {list(vals)}",
                [{"field": "weights", "value": list(vals)}])

    def to_dict(self) -> dict:
        return {"mean_peak": self.mean_peak, "worst_peak": self.worst_peak, "cycle": self.cycle}


@dataclass(frozen=True, eq=False)
class CandidateFigures:
    """One candidate frame and every part of its objective.

    frame : PanelFrame; index : int -- its row in `SearchRegion.grid()` (-1: not on the grid)
    holes_per_class : dict, class (planner.suitability.CLASSES) -> count
    worst_peak_m, mean_peak_m : float, [m] -- over the reachable holes' best branches
    n_riveted : int -- reachable and not unsuitable (what a default plan rivets)
    blow_time_s, move_time_s, cycle_estimate_s : float, [s] -- cycle = blows + moves (+ settle)
    objective : float -- J of the module docstring (nan when no hole is reachable)
    confirmed : bool -- figures from assess_holes and order_holes (else the screening's)
    settle_time_s : float, [s] -- firing waits (`settle_estimate`), confirmed ones only (else
        nan, and not in the screening's cycle)
    """

    frame: PanelFrame
    index: int
    holes_per_class: dict
    worst_peak_m: float
    mean_peak_m: float
    n_riveted: int
    blow_time_s: float
    move_time_s: float
    cycle_estimate_s: float
    objective: float
    confirmed: bool
    settle_time_s: float = math.nan

    @property
    def n_unreachable(self) -> int:
        return int(self.holes_per_class["unreachable"])

    def rank_key(self) -> tuple[int, float]:
        return (self.n_unreachable, self.objective if math.isfinite(self.objective) else math.inf)

    def to_dict(self) -> dict:
        return {
            "frame": self.frame.to_dict(), "index": self.index,
            "holes_per_class": dict(self.holes_per_class),
            "worst_peak_tip_deflection_m": self.worst_peak_m,
            "mean_peak_tip_deflection_m": self.mean_peak_m,
            "n_riveted": self.n_riveted, "blow_time_s": self.blow_time_s,
            "move_time_s": self.move_time_s, "cycle_estimate_s": self.cycle_estimate_s,
            "objective": self.objective, "confirmed": self.confirmed,
            "settle_time_s": self.settle_time_s,
        }


@dataclass(frozen=True, eq=False)
class PlacementAdvice:
    """The answer of `advise_placement`.

    best : CandidateFigures -- the first of `confirmed`
    confirmed : tuple of CandidateFigures -- ranked by the rule, exact figures
    ranked : tuple of CandidateFigures -- the screening's first candidates, by the rule
    current : CandidateFigures -- the pattern's own frame, confirmed
    objective_grid : ndarray, shape region.counts -- the screening objective of every
        candidate (inf where a hole is unreachable), over (x, y, z, yaw)
    unreachable_grid : ndarray, shape region.counts, int -- unreachable holes per candidate
    screening : "map" or "exact"; timings : dict, stage -> [s]
    """

    region: SearchRegion
    weights: PlacementWeights
    thresholds: Thresholds
    rule: str
    n_candidates: int
    n_holes: int
    best: CandidateFigures
    confirmed: tuple[CandidateFigures, ...]
    ranked: tuple[CandidateFigures, ...]
    current: CandidateFigures
    objective_grid: np.ndarray
    unreachable_grid: np.ndarray
    screening: str
    timings: dict


def candidate_frames(pattern: HolePattern, region: SearchRegion) -> np.ndarray:
    """Rows (x, y, z, yaw) of every candidate, shape (m, 4), [m, m, m, rad]."""
    del pattern  # the pattern's roll and pitch are kept; the region gives the rest
    return region.grid()


def frame_of(pattern: HolePattern, row) -> PanelFrame:
    """The candidate frame of row (x, y, z, yaw): the pattern's roll and pitch kept."""
    roll, pitch, _ = pattern.frame.rpy
    return PanelFrame(np.array(row[:3], dtype=float), np.array([roll, pitch, float(row[3])]))


def _rotations(pattern: HolePattern, yaw: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) per candidate, shape (m, 3, 3)."""
    r0 = replace(pattern.frame, rpy=np.array([*pattern.frame.rpy[:2], 0.0])).rotation
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.zeros((yaw.size, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    return rz @ r0


def _push(pattern: HolePattern, rot: np.ndarray) -> np.ndarray:
    """Push directions per candidate and hole, shape (m, n, 3) (Hole pattern's rule)."""
    n = len(pattern)
    if pattern.gun.direction is not None:
        return np.broadcast_to(pattern.gun.direction, (rot.shape[0], n, 3))
    normals = np.where(pattern.has_normal[:, None], pattern.normals, 0.0)
    e = np.einsum("mij,nj->mni", rot, normals)
    e[:, ~pattern.has_normal] = (1.0, 0.0, 0.0)
    return e


@dataclass(frozen=True, eq=False)
class _Screen:
    """Screening of m candidates x n holes.

    tip : (m, n) [m] -- best branch's peak tip deflection (inf: unreachable)
    q : (m, n, 4, 3) [rad] -- every branch; alt : (m, n, 4) bool -- the hole's near-equal
    branches (planner.suitability's rule: same class, within branch_tolerance of the best)
    """

    tip: np.ndarray
    q: np.ndarray
    alt: np.ndarray


def _screen(robot, pattern, rows, vmap, thresholds) -> tuple[_Screen, str]:
    m, n = rows.shape[0], len(pattern)
    rot = _rotations(pattern, rows[:, 3])
    e_all = _push(pattern, rot)
    use_map = vmap is not None and map_applies(vmap, robot, pattern.gun) \
        and bool(np.all(np.abs(e_all[..., 2]) < 1e-9))
    if not use_map and m * n > MAX_EXACT_POINTS:
        why = ("no map" if vmap is None else "the map was built for another gun"
               if not map_applies(vmap, robot, pattern.gun) else "a push direction is not "
               "horizontal")
        raise TooLargeError(
            f"without the vibration map ({why}) every branch is screened by the exact "
            f"response: {m} candidates x {n} holes is more than {MAX_EXACT_POINTS}; use fewer "
            "candidates", [{"field": "region.counts", "n_candidates": m, "n_holes": n,
                            "max_exact_points": MAX_EXACT_POINTS}])
    tip = np.empty((m, n))
    q_all = np.empty((m, n, 4, 3))
    alt = np.empty((m, n, 4), dtype=bool)
    step = max(1, CHUNK_POINTS // n)
    for lo in range(0, m, step):
        sl = slice(lo, min(lo + step, m))
        p = np.einsum("mij,nj->mni", rot[sl], pattern.positions) + rows[sl, None, :3]
        e = e_all[sl]
        k = p.shape[0]
        sol = ik_all(robot, p.reshape(-1, 3))
        q = sol.q.reshape(k, n, 4, 3)
        ok = usable_mask(robot, q, sol.reachable.reshape(k, n, 4), p, thresholds.dead_zone_m)
        if use_map:
            t = map_peak_tip(vmap, q, e)
        else:
            t = np.full((k, n, 4), np.inf)
            idx = np.nonzero(ok)
            if idx[0].size:
                t[idx] = impact_response(robot, q[idx], pattern.gun,
                                         np.broadcast_to(e[..., None, :], q.shape)[idx]
                                         ).peak_tip_deflection
        t = np.where(ok, t, np.inf)
        best = t.min(axis=2)
        tip[sl] = best
        q_all[sl] = q
        cls = _class_index(t, thresholds)
        alt[sl] = (ok & (t <= best[..., None] * (1 + thresholds.branch_tolerance))
                   & (cls == _class_index(best, thresholds)[..., None]))
    return _Screen(tip, q_all, alt), "map" if use_map else "exact"


def _class_index(tip: np.ndarray, th: Thresholds) -> np.ndarray:
    """0 suitable, 1 marginal, 2 unsuitable, 3 unreachable (inf), element-wise."""
    return np.where(~np.isfinite(tip), 3, np.where(tip <= th.suitable_max_m, 0,
                                                   np.where(tip <= th.unsuitable_above_m, 1, 2)))


def _class_counts(tip: np.ndarray, th: Thresholds) -> np.ndarray:
    """Holes per class (CLASSES order) per candidate, shape (m, 4), from tip (m, n)."""
    reach = np.isfinite(tip)
    suit = reach & (tip <= th.suitable_max_m)
    unsuit = reach & (tip > th.unsuitable_above_m)
    marg = reach & ~suit & ~unsuit
    return np.stack([suit.sum(1), marg.sum(1), unsuit.sum(1), (~reach).sum(1)], axis=1)


def _sequence_cycle(q, alt, riveted, seq, start_q, limits) -> np.ndarray:
    """Least move time along hole sequence `seq` per candidate, over its riveted holes, each
    at one of its near-equal branches: planner.ordering's stage 2 (Viterbi), batched over
    candidates; only the legs between near-equal branches are timed. [s], shape (m,).

    q : (m, n, 4, 3) [rad]; alt : (m, n, 4) bool; riveted : (m, n) bool; seq : (n,) int
    """
    step = max(1, CHUNK_POINTS // (4 * len(seq)))  # candidates per block: cache-sized arrays
    return np.concatenate([
        _sequence_cycle_block(q[lo:lo + step], alt[lo:lo + step], riveted[lo:lo + step], seq,
                              start_q, limits) for lo in range(0, q.shape[0], step)])


def _sequence_cycle_block(q, alt, riveted, seq, start_q, limits) -> np.ndarray:
    qs, a, r = q[:, seq], alt[:, seq], riveted[:, seq]
    m, n = r.shape
    idx = np.where(r, np.arange(n), -1)
    prev = np.concatenate([np.full((m, 1), -1), np.maximum.accumulate(idx, axis=1)[:, :-1]], 1)
    first = prev < 0  # the leg from the start configuration (kept in branch slot 0)
    pp = np.maximum(prev, 0)
    q_prev = np.take_along_axis(qs, pp[:, :, None, None], 1)
    q_prev[first] = np.asarray(start_q, dtype=float)
    a_prev = np.take_along_axis(a, pp[:, :, None], 1)
    a_prev[first] = (True, False, False, False)
    pairs = r[:, :, None, None] & a_prev[:, :, :, None] & a[:, :, None, :]  # (m, n, 4, 4)
    c, k, i, j = np.nonzero(pairs)
    cost = np.full((n, m, 4, 4), np.inf)  # hole-major: each step reads one block
    cost[k, c, i, j] = move_time(q_prev[c, k, i], qs[c, k, j], limits)
    value = np.zeros((m, 4))
    value[:, 1:] = np.inf
    rt = np.ascontiguousarray(r.T)
    for h in range(n):
        new = (value[:, :, None] + cost[h]).min(axis=1)
        value = np.where(rt[h, :, None], new, value)
    out = value.min(axis=1)
    return np.where(np.isfinite(out), out, 0.0)


def objective_value(mean, worst, cycle, blow_s, th: Thresholds, w: PlacementWeights):
    """J of the module docstring; mean, worst [m], cycle, blow_s [s] (arrays broadcast)."""
    return (w.mean_peak * mean / th.suitable_max_m + w.worst_peak * worst / th.unsuitable_above_m
            + w.cycle * cycle / blow_s)


def settle_estimate(robot: RobotModel, q_seq, e_seq, legs, gun, tolerance_m: float) -> float:
    """Summed firing waits of a sequence when the moves neither add vibration nor cancel it.

    Each rivet's blows leave the arm ringing (dynamics.response.impact_end_state); the ringing
    decays freely through the next move, in the modes of the next hole (planner.plan's carry
    of the state); the gun fires once the tip envelope is below `tolerance_m`. The plan adds
    the move's own vibration, and its OCP cancels part of the ringing: this is the plan's
    formula with the move's own residual left out.
    q_seq : (k, 3) [rad]; e_seq : (k, 3); legs : (k,) [s], legs[j] ends at hole j -> [s]
    """
    q_seq = np.asarray(q_seq, dtype=float)
    if q_seq.shape[0] < 2:
        return 0.0
    delta, delta_dot = impact_end_state(robot, q_seq[:-1], gun, np.asarray(e_seq)[:-1])
    zeta = gun.damping_ratio
    total = 0.0
    for j, tm in enumerate(target_modes_batch(robot, q_seq[1:])):
        sigma, wd = zeta * tm.omega, tm.omega * math.sqrt(1 - zeta**2)
        fx, fv = free_vibration(tm.participation @ delta[j], tm.participation @ delta_dot[j],
                                tm.omega, sigma, wd, float(legs[j + 1]))
        total += residual_from_state(tm, zeta, fx, fv).settle_time(tolerance_m)
    return float(total)


def _confirm(robot, pattern, frame, index, vmap, th, w, limits, start_q,
             tolerance_m) -> CandidateFigures:
    """Exact figures of one frame: assess_holes (as POST /v1/suitability) and order_holes."""
    p = replace(pattern, frame=frame)
    verdicts = assess_holes(robot, p, th, vmap)
    counts = {c: sum(v.cls == c for v in verdicts) for c in CLASSES}
    tips = np.array([v.peak_tip_deflection_m for v in verdicts if v.reachable])
    kept = [v for v in verdicts if v.reachable and v.cls != "unsuitable"]
    blow = len(kept) * pattern.gun.duration_s
    moves = settle = 0.0
    if kept:
        order = order_holes([np.array([q for _, q in v.alternatives]) for v in kept], start_q,
                            limits, time_limit_s=plan_budget_s(len(kept)))
        moves = order.total_time
        seq = list(order.order)
        settle = settle_estimate(robot, order.q_visits, [kept[h].push_direction for h in seq],
                                 order.leg_times, pattern.gun, tolerance_m)
    worst = float(tips.max()) if tips.size else math.nan
    mean = float(tips.mean()) if tips.size else math.nan
    cycle = blow + moves + settle
    obj = objective_value(mean, worst, cycle, len(pattern) * pattern.gun.duration_s, th, w)
    return CandidateFigures(frame, index, counts, worst, mean, len(kept), blow, moves,
                            cycle, float(obj), True, settle)


def advise_placement(
    robot: RobotModel,
    pattern: HolePattern,
    region: SearchRegion | None = None,
    vmap=None,
    *,
    limits: Limits | None = None,
    start_q=None,
    weights: PlacementWeights | None = None,
    thresholds: Thresholds | None = None,
    n_confirm: int = DEFAULT_CONFIRM,
    n_ranked: int = 10,
    max_candidates: int | None = None,
    settle_tolerance_m: float = SETTLE_TOLERANCE_M,
) -> PlacementAdvice:
    """Rank the candidate frames of `region` for `pattern` (module docstring).

    vmap : VibrationMap or None -- the screening's look-up (None: exact response throughout)
    limits, start_q : the plan's (default the robot's limits and home pose)
    n_confirm : candidates confirmed exactly, 1 to MAX_CONFIRM; n_ranked : screening rows kept
    max_candidates : TooLargeError (413) above it
    settle_tolerance_m : [m] the plan's firing tolerance (the confirmed cycle's waits)
    """
    t_all = time.perf_counter()
    region = region or SearchRegion()
    weights = weights or PlacementWeights()
    th = thresholds or Thresholds()
    limits = limits or robot.limits
    start_q = robot.home if start_q is None else np.asarray(start_q, dtype=float)
    if isinstance(n_confirm, bool) or not isinstance(n_confirm, int) \
            or not 1 <= n_confirm <= MAX_CONFIRM:
        raise InvalidParameterError(
            f"n_confirm must be an integer in [1, {MAX_CONFIRM}], got {n_confirm!r}",
            [{"field": "n_confirm", "value": n_confirm}])
    if max_candidates is not None:
        region.check_size(max_candidates)
    rows = candidate_frames(pattern, region)
    m, n = rows.shape[0], len(pattern)
    blow_s = n * pattern.gun.duration_s
    timings = {}

    t0 = time.perf_counter()
    scr, how = _screen(robot, pattern, rows, vmap, th)
    counts = _class_counts(scr.tip, th)
    reach = np.isfinite(scr.tip)
    n_reach = reach.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n_reach > 0, np.where(reach, scr.tip, 0.0).sum(1) / n_reach, np.nan)
    worst = np.where(n_reach > 0, np.where(reach, scr.tip, -np.inf).max(1), np.nan)
    timings["screen_vibration_s"] = time.perf_counter() - t0

    # the sequence: order_holes at the best candidate by reach and vibration alone
    t0 = time.perf_counter()
    riveted = reach & (scr.tip <= th.unsuitable_above_m)
    vib = objective_value(mean, worst, 0.0, blow_s, th, weights)
    ref = int(np.lexsort((np.nan_to_num(vib, nan=np.inf), counts[:, 3]))[0])
    ref_holes = np.flatnonzero(riveted[ref])
    seq = np.arange(n)
    if ref_holes.size:
        order = order_holes([scr.q[ref, h, scr.alt[ref, h]] for h in ref_holes], start_q, limits,
                            time_limit_s=plan_budget_s(ref_holes.size))
        first = ref_holes[list(order.order)]
        seq = np.concatenate([first, np.setdiff1d(np.arange(n), first)])
    moves = _sequence_cycle(scr.q, scr.alt, riveted, seq, start_q, limits)
    blows = riveted.sum(1) * pattern.gun.duration_s
    obj = objective_value(mean, worst, blows + moves, blow_s, th, weights)
    timings["screen_cycle_s"] = time.perf_counter() - t0

    key = np.lexsort((np.nan_to_num(obj, nan=np.inf), counts[:, 3]))

    def figures(i: int) -> CandidateFigures:
        return CandidateFigures(
            frame_of(pattern, rows[i]), int(i), dict(zip(CLASSES, counts[i].tolist(),
                                                          strict=True)),
            float(worst[i]), float(mean[i]), int(riveted[i].sum()), float(blows[i]),
            float(moves[i]), float(blows[i] + moves[i]), float(obj[i]), False)

    ranked = tuple(figures(int(i)) for i in key[:max(n_ranked, n_confirm)])
    t0 = time.perf_counter()
    confirmed = sorted(
        (_confirm(robot, pattern, c.frame, c.index, vmap, th, weights, limits, start_q,
                  settle_tolerance_m) for c in ranked[:n_confirm]), key=CandidateFigures.rank_key)
    current = _confirm(robot, pattern, pattern.frame, -1, vmap, th, weights, limits, start_q,
                       settle_tolerance_m)
    timings["confirm_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_all
    grid_obj = np.where(counts[:, 3] == 0, obj, np.inf).reshape(region.counts)
    logger.info("placement: %d candidates x %d holes (%s) in %.2f s; best %s J = %.4f",
                m, n, how, timings["total_s"], confirmed[0].frame.to_dict(),
                confirmed[0].objective)
    return PlacementAdvice(
        region=region, weights=weights, thresholds=th, rule=RULE, n_candidates=m, n_holes=n,
        best=confirmed[0], confirmed=tuple(confirmed), ranked=ranked[:n_ranked],
        current=current, objective_grid=grid_obj,
        unreachable_grid=counts[:, 3].reshape(region.counts), screening=how, timings=timings)
