"""The whole plan: a hole pattern in, one validated trajectory with torques and responses out.

verdicts (planner.suitability) -> order and branches (planner.ordering, fast-tsp over move
times) -> one move per leg (planner.motion, the requested backend; the legs of a large plan in
a process pool) -> at each hole the dwell: wait until the arriving arm's vibration envelope is
below the firing tolerance, then the gun's blow train -> the trajectory (planner.trajectory),
checked by planner.validate before the plan is returned.

The vibration the arm carries from one segment to the next is kept: the ringing a rivet leaves
when its last blow ends is still there when the arm arrives at the next hole, so the firing
wait is computed from the arrival state of the whole history (the move's own residual plus the
carried ringing), not from the move alone.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace

import numpy as np

from dynamics.kinematics import jacobian
from dynamics.response import (
    free_vibration,
    impact_end_state,
    impact_response,
    target_modes_batch,
)
from dynamics.rigid_body import gravity, inverse_dynamics
from dynamics.robot import RobotModel
from planner import ahead, workers
from planner import budget as work
from planner.band import replay
from planner.errors import InfeasibleMotionError, PlanTimeoutError, UnreachableError
from planner.motion import plan_move
from planner.motion.request import MoveOptions, MoveRequest
from planner.ordering import order_holes, plan_budget_s
from planner.request import PlanRequest
from planner.resonance import resonance_warnings
from planner.result import PlannedHole, PlanResult, PlanSummary, Rejection
from planner.suitability import SUITABLE_MAX_M, Thresholds, assess_holes
from planner.trajectory import DwellSegment, MoveSegment, PlanTrajectory
from planner.validate import validate_trajectory

logger = logging.getLogger(__name__)

PARALLEL_MIN_LEGS = 48  # below this the pool's start-up costs more than it saves
REPLAN_ROUNDS = 2  # robust plans: re-plans of the legs whose true departure states make the
# band's worst case wait longer
REPLAN_ABOVE_S = 0.01  # [s] ... by more than this (nominal plans: one re-plan of such a leg)
VALIDATION_STEP_S = 1e-2  # plus every breakpoint; each move passed it at 0.5 ms already

Progress = Callable[[float], None]
_POOL: ProcessPoolExecutor | None = None
_POOL_LOCK = threading.Lock()  # a service may start the pool while a plan asks for it


def _prepare_worker(robot: RobotModel | None, shared=None) -> None:
    workers.init_worker(shared)  # dies with its parent; sees cancelled plans
    if robot is not None:
        from planner.motion.ocp import OcpBackend  # noqa: PLC0415 -- in the worker only

        OcpBackend().prepare(robot)


def _pool(robot: RobotModel | None = None) -> ProcessPoolExecutor:
    """One pool per process, kept warm between plans (its workers cache their solvers).

    Workers start from a fork server where the platform has one: forking a process that runs
    threads (the service does) can copy a lock another thread holds and hang the child. The
    fork server imports the planner once, so a worker starts without importing it again.
    With `robot`, a new pool's workers build every OCP solver for it as they start.
    """
    with _POOL_LOCK:
        return _POOL or _new_pool(robot)


def _new_pool(robot: RobotModel | None) -> ProcessPoolExecutor:
    global _POOL
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else None)
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(["planner.forkserver_guard", "planner.plan"])
    _POOL = ProcessPoolExecutor(max_workers=max(1, min(os.cpu_count() or 1, 8)),
                                mp_context=ctx, initializer=_prepare_worker,
                                initargs=(robot, workers.shared_generation(ctx)))
    return _POOL


def start_pool(robot: RobotModel | None = None) -> None:
    """Start the worker processes now rather than at the first large plan (a service does
    this at start-up); with `robot`, each also builds its OCP solvers for it. Returns once
    every worker is up and ready."""
    pool = _pool(robot)
    n = pool._max_workers or 1
    if n == 1:
        pool.submit(_meet, None).result()
        return
    with pool._mp_context.Manager() as manager:
        barrier = manager.Barrier(n)
        for f in [pool.submit(_meet, barrier) for _ in range(n)]:
            f.result()


def _meet(barrier) -> None:
    """Hold a worker until every worker holds one (so that each of n tasks starts its own)."""
    if barrier is not None:
        barrier.wait(timeout=600)


def shutdown_pool(kill: bool = False) -> None:
    """Stop the worker processes of large plans (a later plan starts them again); `kill`
    ends them at once instead of letting running legs finish."""
    global _POOL
    with _POOL_LOCK:
        pool, _POOL = _POOL, None
    if pool is None:
        return
    if kill:
        for proc in list((pool._processes or {}).values()):
            proc.kill()
    pool.shutdown(wait=not kill, cancel_futures=True)


def _plan_legs(requests: list[MoveRequest], backend: str, gen: int = 0) -> list | None:
    moves = []
    for r in requests:
        if gen and workers.cancelled(gen):
            return None  # the plan was cancelled: free the worker
        moves.append(plan_move(r, backend=backend))
    return moves


CANCEL_WAIT_S = 0.5  # a cancelled plan's running legs get this long before the pool is ended


AHEAD_CHUNKS = 4  # chunks in flight per worker: a re-plan waits behind at most these


def _moves(requests, backend, deadline, progress, check=None, known=None) -> list:
    """Every leg's Move, in order; in parallel over the cores for a large plan.

    check : callable(k, Move) -> MoveRequest or None, optional -- called in leg order as the
        moves come in; a request it returns is planned in place of leg k (a re-plan, sent to
        the pool ahead of the legs not yet sent, while the pool goes on with the others), and
        check sees that move next
    known : {k: Move}, optional -- legs already planned from requests[k] (planner.ahead)
    """
    check = check or (lambda _k, _move: None)
    known = known or {}
    moves = []
    if len(requests) < PARALLEL_MIN_LEGS:
        for i, req in enumerate(requests):
            move = known.get(i)
            while True:
                if time.monotonic() > deadline:
                    raise PlanTimeoutError(
                        "the plan ran past its time limit while timing moves",
                        [{"stage": "moves", "legs_done": i}],
                    )
                move = plan_move(req, backend=backend) if move is None else move
                if (again := check(i, move)) is None:
                    break
                req, move = again, None
            moves.append(move)
            progress(0.2 + 0.7 * (i + 1) / len(requests))
        return moves
    pool = _pool()
    n_workers = pool._max_workers or 1
    todo = [k for k in range(len(requests)) if k not in known]
    chunks = _chunks(todo, n_workers)
    gen = workers.next_generation()
    futures: list = []  # every future sent, chunks and re-plans (to cancel them)
    sent: list = []  # the chunks' futures, in order

    def top_up() -> None:
        # the window counts the chunks finished, consumed or not: while this process waits
        # for a re-plan (queued behind the window), the workers go on with the next chunks
        finished = sum(f.done() for f in sent)
        while len(sent) < len(chunks) and len(sent) - finished < AHEAD_CHUNKS * n_workers:
            legs = [requests[k] for k in chunks[len(sent)]]
            sent.append(pool.submit(_plan_legs, legs, backend, gen))
            futures.append(sent[-1])

    def result(fut) -> list:
        while not fut.done():
            left = deadline - time.monotonic()
            if left <= 0:
                raise PlanTimeoutError(
                    "the plan ran past its time limit while timing moves",
                    [{"stage": "moves", "legs_done": len(moves)}],
                )
            wait([fut, *(f for f in sent if not f.done())], timeout=left,
                 return_when=FIRST_COMPLETED)
            top_up()
        return fut.result()

    def take(move) -> None:  # leg len(moves), as check accepts it
        while (again := check(len(moves), move)) is not None:
            futures.append(pool.submit(_plan_legs, [again], backend, gen))
            move = result(futures[-1])[0]
        moves.append(move)

    try:
        top_up()
        for c in range(len(chunks)):
            legs = result(sent[c])
            top_up()
            for k, move in zip(chunks[c], legs, strict=True):
                while len(moves) < k:
                    take(known[len(moves)])
                take(move)
            progress(0.2 + 0.7 * (c + 1) / len(chunks))
        while len(moves) < len(requests):
            take(known[len(moves)])
    except BaseException:
        _cancel_legs(futures, gen)
        raise
    return moves


def _chunks(legs: list, n_workers: int) -> list:
    """The legs in chunks for the pool: 1/16 of a worker's share, or less near the end, where
    each is a quarter of what is left per worker (at least 2): the last ones finish close
    together (a move takes 10-50 ms; one more round trip to a worker well under one; the
    1000-hole grid's last chunk of 32 legs kept one core idle for 0.9-1.0 s)."""
    size = max(2, math.ceil(len(legs) / (16 * n_workers)))
    chunks, lo = [], 0
    while lo < len(legs):
        step = min(size, max(2, math.ceil((len(legs) - lo) / (4 * n_workers))))
        chunks.append(legs[lo : lo + step])
        lo += step
    return chunks


def _cancel_legs(futures, gen: int) -> None:
    """Stop a failed or timed-out plan's legs: queued ones are dropped, running ones return
    at their next leg; a leg still running CANCEL_WAIT_S later ends with its worker."""
    workers.cancel(gen)
    for f in futures:
        f.cancel()
    end = time.monotonic() + CANCEL_WAIT_S
    while any(f.running() for f in futures) and time.monotonic() < end:
        time.sleep(0.01)
    if any(f.running() for f in futures):
        logger.warning("ending the worker processes: a cancelled plan's move still runs")
        shutdown_pool(kill=True)


def _thresholds(request: PlanRequest) -> Thresholds:
    limit = request.options.max_tip_deflection_m
    return Thresholds(suitable_max_m=min(SUITABLE_MAX_M, limit), unsuitable_above_m=limit)


def _check_start(robot: RobotModel, q) -> None:
    bad = np.flatnonzero((q < robot.joint_min) | (q > robot.joint_max))
    if bad.size:
        j = int(bad[0])
        raise InfeasibleMotionError(
            f"start_q[{j}] = {q[j]:.6g} rad is outside the joint range "
            f"[{robot.joint_min[j]:.6g}, {robot.joint_max[j]:.6g}]",
            [{"field": "start_q", "index": j, "value": float(q[j])}],
        )


def plan(
    request: PlanRequest, robot: RobotModel, vmap=None, progress: Progress | None = None
) -> PlanResult:
    """Plan `request` for `robot`; raise a typed error when nothing can be planned.

    vmap : VibrationMap or None -- screens IK branches (planner.suitability)
    progress : callable(float in [0, 1]) or None
    """
    t_start = time.perf_counter()
    deadline = time.monotonic() + request.options.time_limit_s
    progress = progress or (lambda _f: None)
    opts = request.options
    pattern = request.pattern
    start_q = np.asarray(request.start_q, dtype=float)
    _check_start(robot, start_q)
    work.check_pattern(len(pattern), pattern.gun, robot, request.budget)
    stages: dict[str, float] = {}

    t0 = time.perf_counter()
    verdicts = assess_holes(robot, pattern, _thresholds(request), vmap)
    stages["verdicts"] = time.perf_counter() - t0
    usable = [
        v
        for v in verdicts
        if v.reachable and not (opts.reject_unsuitable and v.cls == "unsuitable")
    ]
    kept = {id(v) for v in usable}  # identity: comparing verdicts field by field is O(n^2)
    rejected = tuple(Rejection(v.id, v.cls, v.reason or v.cls) for v in verdicts
                     if id(v) not in kept)
    if not usable:
        raise UnreachableError(
            f"none of the {len(verdicts)} holes can be riveted: "
            + "; ".join(f"{r.id}: {r.reason}" for r in rejected[:5])
            + (" ..." if len(rejected) > 5 else ""),
            [{"id": r.id, "class": r.cls, "reason": r.reason} for r in rejected],
        )
    progress(0.1)

    t0 = time.perf_counter()
    budget = min(plan_budget_s(len(usable)), max(deadline - time.monotonic(), 0.05) / 4)
    # robust: the OCP bounds each arrival in the band's models too, each leg departing from
    # that model's own ringing of the blows
    band = opts.robust if (opts.robust is not None and opts.timing == "ocp"
                           and opts.cancel_ringing) else None
    tour = ([np.array([q for _, q in v.alternatives]) for v in usable], start_q,
            request.limits)
    closed, as_given = opts.return_to_start, opts.ordering == "as_given"
    planned: dict = {}  # legs planned ahead, while the ordering ran (planner.ahead)
    if len(usable) + closed >= PARALLEL_MIN_LEGS and not as_given:
        order, planned = ahead.order_planning_ahead(
            _pool().submit(order_holes, *tour, closed=closed, time_limit_s=budget),
            lambda: order_holes(*tour, closed=closed, time_limit_s=budget * ahead.QUICK_SHARE),
            lambda o: _leg_requests(robot, request, [usable[h] for h in o.order],
                                    [o.q[h] for h in o.order], band)[1],
            lambda reqs, gen: _pool().submit(_plan_legs, reqs, opts.timing, gen),
            deadline)
    else:
        order = order_holes(*tour, closed=closed, as_given=as_given, time_limit_s=budget)
    seq = [usable[h] for h in order.order]
    configs = [order.q[h] for h in order.order]
    stages["ordering"] = time.perf_counter() - t0
    progress(0.2)

    t0 = time.perf_counter()
    gun = pattern.gun
    seq = riveted_verdicts(robot, seq, configs, gun)
    ringing, requests = _leg_requests(robot, request, seq, configs, band)
    known = {k: planned[key] for k, r in enumerate(requests)
             if (key := ahead.leg_key(r)) in planned}
    stages["legs_planned_ahead"], stages["legs_taken_ahead"] = len(planned), len(known)
    work.check_moves([r.distance for r in requests], request.limits,
                     len(seq) * gun.duration_s, request.budget)
    try:
        targets = target_modes_batch(robot, np.array([r.target_q for r in requests]))
        carry = _Replanner(targets, ringing, gun, opts.settle_tolerance_m, len(seq), deadline)
        # the true departure states are carried in leg order as the moves come in, and a leg
        # whose true departure makes the arm wait longer than planned is planned again from
        # it, while the pool goes on with the later legs
        moves = _moves(requests, opts.timing, deadline, progress,
                       carry.check if (opts.cancel_ringing and opts.timing == "ocp"
                                       and band is None) else None, known)
        chain = carry.chain(moves, targets, ringing, gun, opts.settle_tolerance_m)
        replanned = carry.replanned
        if opts.robust is not None:  # fire when the band's worst case is below tolerance
            zetas, stiff = opts.robust.firing_models(robot, gun.damping_ratio)
            dirs = np.array([v.push_direction for v in seq])
            worst = replay(robot, moves, np.array(configs), dirs, gun, zetas, stiff,
                           opts.settle_tolerance_m)
            for _ in range(REPLAN_ROUNDS if band is not None else 0):
                # robust legs whose true departure states make the band wait longer
                late = [k for k in range(len(seq)) if worst.settle_s[k] > moves[k].info.get(
                    "band_wait_s", math.inf) + REPLAN_ABOVE_S]
                if not late or time.monotonic() > deadline:
                    break
                pick = [0, *band.ocp_indices]
                again = _moves([replace(moves[k].request, current_state=worst.departures[k, 0],
                                        band_states=worst.departures[k, pick[1:]])
                                for k in late], opts.timing, deadline, lambda _f: None)
                for k, m in zip(late, again, strict=True):
                    moves[k] = m
                replanned += len(late)
                worst = replay(robot, moves, np.array(configs), dirs, gun, zetas, stiff,
                               opts.settle_tolerance_m)
            chain = _settle_chain(moves, targets, ringing, gun, opts.settle_tolerance_m,
                                  waits=worst.settle_s)
    except InfeasibleMotionError as exc:
        raise InfeasibleMotionError(
            f"a move cannot hold the limits: {exc.message}",
            exc.details + [{"legs": len(requests), "holes": [v.id for v in seq]}],
        ) from exc
    stages["moves"] = time.perf_counter() - t0
    stages["legs_replanned"] = replanned

    t0 = time.perf_counter()
    segments, holes = _timeline(seq, configs, moves, targets, chain, gun)
    traj = PlanTrajectory(robot=robot, segments=tuple(segments), zeta=gun.damping_ratio)
    stages["dwell"] = time.perf_counter() - t0
    work.check_duration(traj.duration, request.budget, "the firing waits included")

    t0 = time.perf_counter()
    end_q = start_q if opts.return_to_start else configs[-1]
    report = validate_trajectory(
        traj, robot, request.limits, current_q=start_q, target_q=end_q, max_step_s=VALIDATION_STEP_S
    )
    if not report.ok:
        raise InfeasibleMotionError(
            f"the plan's trajectory breaks a limit: {report.message()}",
            [v.to_dict() for v in report.violations],
        )
    stages["validation"] = time.perf_counter() - t0
    if time.monotonic() > deadline:
        raise PlanTimeoutError("the plan ran past its time limit", [{"stage": "validation"}])

    summary = _summary(
        len(verdicts), holes, rejected, traj, moves, robot, time.perf_counter() - t_start, gun
    )
    progress(1.0)
    logger.info(
        "planned %d of %d holes in %.3f s (%s)",
        len(holes),
        len(verdicts),
        summary.solve_time_s,
        {k: round(v, 4) for k, v in stages.items()},
    )
    return PlanResult(
        request=request,
        order=tuple(v.id for v in seq),
        holes=tuple(holes),
        rejected=rejected,
        summary=summary,
        trajectory=traj,
        stage_times_s=stages,
    )


def _leg_requests(robot, request: PlanRequest, seq, configs, band) -> tuple:
    """The legs of the tour through `seq` (verdicts) at `configs` -> (ringing (n, 6): each
    hole's blow train's, requests: one MoveRequest per leg)."""
    opts, gun = request.options, request.pattern.gun
    start_q = np.asarray(request.start_q, dtype=float)
    move_opts = MoveOptions(
        zeta=gun.damping_ratio,
        settle_tolerance_m=opts.settle_tolerance_m,
        vibration_weight_s=opts.vibration_weight,
    )
    path = [start_q] + list(configs) + ([start_q] if opts.return_to_start else [])
    # hole k's departure state follows from its pose, gun and arrival state: every leg is
    # first planned from the ringing its hole's blows leave after an arrival at rest, so the
    # legs stay parallel; `_settle_chain` then carries the true states and re-plans the legs
    # whose true arrival is above the tolerance
    ringing = blow_ringing(robot, seq, configs, gun)
    starts = [np.zeros(6)] + (list(ringing) if opts.cancel_ringing else
                              [np.zeros(6)] * len(ringing))
    band_starts = _band_ringing(robot, seq, configs, gun, band, len(path) - 1)
    requests = [
        MoveRequest(robot, a, b, request.limits, move_opts, current_state=x0, band=band,
                    band_states=xb)
        for a, b, x0, xb in zip(path[:-1], path[1:], starts[: len(path) - 1], band_starts,
                                strict=True)
    ]
    return ringing, requests


def blow_ringing(robot, seq, configs, gun) -> np.ndarray:
    """The state (d, d') each hole's blow train leaves at its end, from rest: (n, 6)."""
    if not seq:
        return np.zeros((0, 6))
    d, dd = impact_end_state(robot, np.array(configs), gun,
                             np.array([v.push_direction for v in seq]))
    return np.hstack([d, dd])


def _band_ringing(robot, seq, configs, gun, band, n_legs) -> list:
    """Per leg, the departure state in each of the band's OCP models (`Band.ocp_models`):
    the ringing of the blows at the hole it leaves, from an arrival at rest, (m, 6); None
    per leg without a band."""
    if band is None:
        return [None] * n_legs
    zetas, stiff = band.ocp_models(robot)
    per_model = [blow_ringing(replace(robot, stiffness=k), seq, configs,
                              replace(gun, damping_ratio=float(z)))
                 for z, k in zip(zetas, stiff, strict=True)]
    states = np.stack(per_model, axis=1) if seq else np.zeros((0, len(zetas), 6))
    out = [np.zeros((len(zetas), 6))] + list(states)
    return out[:n_legs]


def replace_state(request: MoveRequest, state) -> MoveRequest:
    """The same move from another departure state (6,)."""
    return replace(request, current_state=state)


@dataclass(frozen=True)
class SettleChain:
    """The vibration carried over a plan under the model of record.

    departures : per leg, the state (6,) it truly starts in; arrivals : per leg, its Arrival
    from that state; settle_s : per hole, the wait before the first blow [s]
    """

    departures: list
    arrivals: list
    settle_s: list


def _departure(arrival, tm, settle: float, ringing, gun) -> np.ndarray:
    """The state (6,) the next leg departs in: the arrival's free decay over the wait and the
    blow train, plus the blows' ringing."""
    zeta = gun.damping_ratio
    sigma, wd = zeta * tm.omega, tm.omega * math.sqrt(1 - zeta**2)
    ex, ev = free_vibration(arrival.eta, arrival.eta_dot, tm.omega, sigma, wd,
                            settle + gun.duration_s)
    return np.r_[tm.shapes @ ex, tm.shapes @ ev] + ringing


def _settle_chain(moves, targets, ringing, gun, tolerance, waits=None) -> SettleChain:
    """Carry (d, d') leg to leg: each move's arrival from the state it truly starts in (its
    planned arrival mapped through its transition), the wait until the envelope is below the
    tolerance (or the given waits (holes,) [s]), the dwell's free decay plus the blows'
    ringing."""
    x = np.zeros(6)
    departures, arrivals, settles = [], [], []
    for k, move in enumerate(moves):
        tm = targets[k]
        arrival = move.residual.from_departure(tm, move.request.current_state, x)
        departures.append(x)
        arrivals.append(arrival)
        if k >= len(ringing):  # the way back to the start
            break
        settle = arrival.settle_time(tolerance) if waits is None else float(waits[k])
        if not math.isfinite(settle):
            raise InfeasibleMotionError(
                f"the arm never settles at hole {k} with zero damping",
                [{"hole": k, "residual_tip_m": arrival.tip_amplitude}],
            )
        settles.append(settle)
        x = _departure(arrival, tm, settle, ringing[k], gun)
    return SettleChain(departures, arrivals, settles)


class _Replanner:
    """`_moves`'s check for nominal OCP plans: carries the true departure state leg by leg
    (as `_settle_chain`) and asks for a leg again, once, from the state it truly departs in
    when that makes the arm wait more than REPLAN_ABOVE_S longer than the leg planned (not
    after the plan's deadline, `time.monotonic()`: the leg's move then stands)."""

    def __init__(self, targets, ringing, gun, tolerance: float, n_holes: int,
                 deadline: float = math.inf):
        self.targets, self.ringing, self.gun = targets, ringing, gun
        self.tolerance, self.n_holes, self.deadline = tolerance, n_holes, deadline
        self.x = np.zeros(6)  # the departure state of the next leg to check
        self.asked: set[int] = set()
        self.replanned = 0
        self.kept = SettleChain([], [], [])  # the accepted legs' chain, as `_settle_chain`'s
        self.whole = True  # False once a leg never settles (`_settle_chain` then says why)

    def check(self, k: int, move) -> MoveRequest | None:
        tm = self.targets[k]
        arrival = move.residual.from_departure(tm, move.request.current_state, self.x)
        if k >= self.n_holes:  # the way back to the start
            self._keep(arrival)
            return None
        settle = arrival.settle_time(self.tolerance)
        if not math.isfinite(settle):
            self.whole = False
            return None
        late = settle > move.settle_time(self.tolerance) + REPLAN_ABOVE_S
        if late and k not in self.asked and time.monotonic() < self.deadline:
            self.asked.add(k)
            self.replanned += 1
            return replace_state(move.request, self.x)
        self._keep(arrival, settle)
        self.x = _departure(arrival, tm, settle, self.ringing[k], self.gun)
        return None

    def _keep(self, arrival, settle: float | None = None) -> None:
        self.kept.departures.append(self.x)
        self.kept.arrivals.append(arrival)
        if settle is not None:
            self.kept.settle_s.append(settle)

    def chain(self, moves, targets, ringing, gun, tolerance) -> SettleChain:
        """`_settle_chain` of the moves it accepted: the states it carried (the same
        computation, leg by leg), unless a leg never settles."""
        if self.whole and len(self.kept.arrivals) == len(moves):
            return self.kept
        return _settle_chain(moves, targets, ringing, gun, tolerance)


def _timeline(seq, configs, moves, targets, chain: SettleChain, gun):
    """Segments on one clock, with the carried states of `chain`."""
    segments, holes = [], []
    clock = 0.0
    for k, move in enumerate(moves):
        tm = targets[k]
        segments.append(MoveSegment(t0=clock, move=move, target=tm,
                                    departure_state=chain.departures[k]))
        clock += move.duration
        if k >= len(seq):
            break
        dwell = DwellSegment(t0=clock, hole=k, q=np.asarray(configs[k]),
                             e=seq[k].push_direction, gun=gun, settle_s=chain.settle_s[k],
                             target=tm)
        segments.append(dwell)
        holes.append(
            PlannedHole(
                verdict=seq[k],
                arrival_s=clock,
                fire_s=dwell.fire_s,
                departure_s=clock + dwell.duration,
                residual_tip_m=chain.arrivals[k].tip_amplitude,
                move_backend=move.backend,
                move_status=move.status,
            )
        )
        clock += dwell.duration
    return segments, holes


def riveted_verdicts(robot, seq, configs, gun) -> list:
    """The verdicts with the branch, q and figures of the configuration the ordering chose
    (the pose the trajectory rivets at), which may be another near-equal branch."""
    out = list(seq)
    moved = [k for k, (v, q) in enumerate(zip(seq, configs, strict=True))
             if not np.array_equal(v.q, q)]
    if not moved:
        return out
    resp = impact_response(robot, np.array([configs[k] for k in moved]), gun,
                           np.array([seq[k].push_direction for k in moved]))
    for i, k in enumerate(moved):
        v = seq[k]
        branch = next((b for b, q in v.alternatives if np.array_equal(q, configs[k])), None)
        if branch is None:
            raise InfeasibleMotionError(
                f"hole {v.id!r}: the ordering chose a configuration no branch has",
                [{"id": v.id, "q": np.asarray(configs[k]).tolist()}],
            )
        out[k] = replace(v, branch=branch, q=np.asarray(configs[k]).copy(),
                         peak_deflection_rad=resp.peak_deflection[i].copy(),
                         peak_tip_deflection_m=float(resp.peak_tip_deflection[i]),
                         natural_frequencies_hz=resp.natural_frequencies_hz[i].copy())
    return out


def _max_torques(robot, traj, holes, gun):
    """max |tau_rigid| over the moves (2 ms and every breakpoint) and the dwells, and
    max |tau_total| including the impact torque at the blows' peak force, each (3,), [N m]."""
    table = traj.piece_table  # the moves' pieces (a plan's moves have Profiles), at once
    q, qd, qdd, _ = table.at_local(*table.move_samples(2e-3))
    rigid = np.abs(inverse_dynamics(robot, q, qd, qdd)).max(axis=0)  # one batched call
    q_h = np.array([h.verdict.q for h in holes])
    e_h = np.array([h.verdict.push_direction for h in holes])
    g_h = gravity(robot, q_h)
    imp = np.einsum("nji,nj->ni", jacobian(robot, q_h), e_h) * gun.force_n
    total = np.maximum(rigid, np.abs(g_h + imp).max(axis=0))
    return np.maximum(rigid, np.abs(g_h).max(axis=0)), total


def _summary(n_holes, holes, rejected, traj, moves, robot, solve_s, gun) -> PlanSummary:
    rigid, total = _max_torques(robot, traj, holes, gun)
    motion = float(sum(m.duration for m in moves))
    riveting = float(sum(h.departure_s - h.fire_s for h in holes))
    settling = float(sum(h.fire_s - h.arrival_s for h in holes))
    tips = [h.verdict.peak_tip_deflection_m for h in holes]
    return PlanSummary(
        n_holes=n_holes,
        n_planned=len(holes),
        n_rejected=len(rejected),
        cycle_time_s=traj.duration,
        motion_time_s=motion,
        riveting_time_s=riveting,
        settling_time_s=settling,
        max_abs_torque_nm=total,
        max_abs_rigid_torque_nm=rigid,
        max_tip_deflection_m=float(max(tips)),
        max_residual_vibration_m=float(max(h.residual_tip_m for h in holes)),
        solve_time_s=solve_s,
        warnings=resonance_warnings([h.verdict.id for h in holes], [
            h.verdict.natural_frequencies_hz for h in holes], gun.frequency_hz),
    )
