"""The whole plan: a hole pattern in, one validated trajectory with torques and responses out.

verdicts (planner.suitability) -> order and branches (planner.ordering, fast-tsp over move
times) -> one move per leg (planner.motion, the requested backend; the legs of a large plan in
a process pool, planner.leg_pool, some planned while the ordering runs, planner.ahead) -> at
each hole the dwell: wait until the arriving arm's vibration envelope is below the firing
tolerance, then the gun's blow train -> the trajectory (planner.trajectory), checked by
planner.validate before the plan is returned.

The vibration the arm carries from one segment to the next is kept (planner.settle_chain): the
ringing a rivet leaves when its last blow ends is still there when the arm arrives at the next
hole, so the firing wait is computed from the arrival state of the whole history (the move's
own residual plus the carried ringing), not from the move alone.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from dynamics.kinematics import jacobian
from dynamics.response import impact_response, target_modes_batch
from dynamics.rigid_body import gravity, inverse_dynamics
from dynamics.robot import RobotModel
from planner import ahead, leg_pool
from planner import budget as work
from planner.band import replay
from planner.errors import InfeasibleMotionError, PlanTimeoutError, UnreachableError
from planner.motion.request import MoveOptions, MoveRequest
from planner.ordering import order_holes, plan_budget_s
from planner.request import PlanRequest
from planner.resonance import resonance_warnings
from planner.result import PlannedHole, PlanResult, PlanSummary, Rejection
from planner.settle_chain import (
    REPLAN_ABOVE_S,
    Replanner,
    SettleChain,
    band_ringing,
    blow_ringing,
    settle_chain,
)
from planner.suitability import SUITABLE_MAX_M, Thresholds, assess_holes
from planner.trajectory import DwellSegment, MoveSegment, PlanTrajectory
from planner.validate import validate_trajectory

logger = logging.getLogger(__name__)

REPLAN_ROUNDS = 2  # robust plans: re-plans of the legs whose true departure states make the
# band's worst case wait longer by more than REPLAN_ABOVE_S (nominal plans: one re-plan of such
# a leg, planner.settle_chain.Replanner)
VALIDATION_STEP_S = 1e-2  # plus every breakpoint; each move passed it at 0.5 ms already

Progress = Callable[[float], None]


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
    if len(usable) + closed >= leg_pool.PARALLEL_MIN_LEGS and not as_given:
        order, planned = ahead.order_planning_ahead(
            leg_pool.pool().submit(order_holes, *tour, closed=closed, time_limit_s=budget),
            lambda: order_holes(*tour, closed=closed, time_limit_s=budget * ahead.QUICK_SHARE),
            lambda o: _leg_requests(robot, request, [usable[h] for h in o.order],
                                    [o.q[h] for h in o.order], band)[1],
            lambda reqs, gen: leg_pool.pool().submit(leg_pool.plan_legs, reqs, opts.timing, gen),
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
        carry = Replanner(targets, ringing, gun, opts.settle_tolerance_m, len(seq), deadline)
        # the true departure states are carried in leg order as the moves come in, and a leg
        # whose true departure makes the arm wait longer than planned is planned again from
        # it, while the pool goes on with the later legs
        nominal = opts.cancel_ringing and opts.timing == "ocp" and band is None
        moves = leg_pool.leg_moves(requests, opts.timing, deadline, progress,
                                   carry.check if nominal else None, known)
        chain = carry.chain(moves)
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
                again = leg_pool.leg_moves(
                    [replace(moves[k].request, current_state=worst.departures[k, 0],
                             band_states=worst.departures[k, pick[1:]]) for k in late],
                    opts.timing, deadline, lambda _f: None)
                for k, m in zip(late, again, strict=True):
                    moves[k] = m
                replanned += len(late)
                worst = replay(robot, moves, np.array(configs), dirs, gun, zetas, stiff,
                               opts.settle_tolerance_m)
            chain = settle_chain(moves, targets, ringing, gun, opts.settle_tolerance_m,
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
    # legs stay parallel; `settle_chain` then carries the true states and re-plans the legs
    # whose true arrival is above the tolerance
    ringing = blow_ringing(robot, seq, configs, gun)
    starts = [np.zeros(6)] + (list(ringing) if opts.cancel_ringing else
                              [np.zeros(6)] * len(ringing))
    band_starts = band_ringing(robot, seq, configs, gun, band, len(path) - 1)
    requests = [
        MoveRequest(robot, a, b, request.limits, move_opts, current_state=x0, band=band,
                    band_states=xb)
        for a, b, x0, xb in zip(path[:-1], path[1:], starts[: len(path) - 1], band_starts,
                                strict=True)
    ]
    return ringing, requests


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
