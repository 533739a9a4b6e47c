"""How soon could any jerk-limited move fire? A lower bound per leg, against the OCP's plan.

The flat example's settling is mode 3 (near the blow rate's second harmonic): the blows ring it
up, and the OCP waits for it to decay. Is that the OCP's fault or the jerk limit's? For each
leg of the OCP's nominal plan this computes, independently of the OCP's NLP, a lower bound on
the time to fire T + tau of ANY rest-to-rest move on a fine grid (N = 48 intervals of constant
jerk, every joint within its acceleration and jerk limit; velocity and torque left out, which
only loosens the bound):

    for each move time T on a grid from ruckig's time-optimal T_r up to 3 T_r:
        r3(T) = min |z_3| over all such moves of time T (an LP: z_3 is linear in the knot
                accelerations at fixed T; |z| is bounded below by the largest of 16
                projections, so the LP's optimum is a lower bound of the true minimum),
        tau(T) >= ln(|J phi_3| r3(T) / w_d3 / tol) / sigma_3 (mode 3 alone, decaying freely),
    bound = min over T of T + max(0, tau(T)).

The modes along the path are ruckig's (`planner.motion.ocp_modes`, the OCP's own model), the
departure state the leg's true one (the plan's carried ringing). Printed: per-leg medians and
the sums over the plan of the OCP's T + tau, of the bound, and the plan's floor (ruckig's time
with no waiting), and the cycle the bound allows against the floor.

Usage: python bench/fire_bound.py [--pattern flat] [--legs 0] [--n 48]
"""

from __future__ import annotations

import argparse
import logging
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from dynamics.robot import paper_robot
from dynamics.vibration_map import default_map
from planner.motion import OcpBackend
from planner.motion.ocp_problem import MoveProblem
from planner.motion.ruckig_backend import ruckig_profile
from planner.pattern import read_pattern
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest
from planner.trajectory import MoveSegment

ROOT = Path(__file__).resolve().parents[1]
ANGLES = np.exp(-2j * np.pi * np.arange(16) / 16)


def min_mode3(problem: MoveProblem, t_scaled: float) -> float | None:
    """min |z_3| [modal units] over jerk- and acceleration-limited moves of time T~ (LP lower
    bound), or None if no such move exists at that time."""
    n = problem.n
    gain, carried = problem.modal_map(np.array([t_scaled]))
    g3, c3 = gain[0, :, 2], carried[0, 2]  # (3(n-1),), complex
    nv = 3 * (n - 1)
    h = t_scaled / n
    # variables: a~ (n-1, 3) row-major, then t
    a_ub, b_ub = [], []
    for k in range(n):  # jerk: |a_{k+1} - a_k| <= kappa h per joint (a_0 = a_n = 0)
        for j in range(3):
            row = np.zeros(nv + 1)
            if k < n - 1:
                row[3 * k + j] += 1.0
            if k > 0:
                row[3 * (k - 1) + j] -= 1.0
            lim = problem.kappa[j] * h
            a_ub += [row, -row]
            b_ub += [lim, lim]
    for u in ANGLES:  # Re(u z_3) <= t for 16 directions u: t >= |z_3| cos(pi / 16)
        row = np.r_[(u * g3).real, -1.0]
        a_ub.append(row)
        b_ub.append(-(u * c3).real)
    m = np.arange(1, n)
    a_eq, b_eq = [], []
    for j in range(3):
        row = np.zeros(nv + 1)
        row[j:nv:3] = 1.0
        a_eq.append(row)
        b_eq.append(0.0)
        row = np.zeros(nv + 1)
        row[j:nv:3] = h**2 * (n - m)
        a_eq.append(row)
        b_eq.append(problem.delta_scaled[j])
    a_max = problem.request.limits.acceleration * problem.a_scale
    bounds = [(-a_max[i % 3], a_max[i % 3]) for i in range(nv)] + [(0, None)]
    cost = np.zeros(nv + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=np.array(a_ub), b_ub=np.array(b_ub), A_eq=np.array(a_eq),
                  b_eq=np.array(b_eq), bounds=bounds, method="highs")
    return float(res.x[-1]) if res.status == 0 else None


def leg_bound(request, n: int) -> tuple[float, float]:
    """(lower bound on T + tau [s], ruckig's time T_r [s]) for one leg."""
    lim = request.limits
    warm = ruckig_profile(request.current_q, request.target_q, lim.velocity,
                          lim.acceleration, lim.jerk)
    problem = MoveProblem(OcpBackend(n_intervals=n), replace(request, band=None), warm)
    tm, zeta, tol = problem.tm, request.options.zeta, request.options.settle_tolerance_m
    wd3 = tm.omega[2] * math.sqrt(1 - zeta**2)
    sigma3 = zeta * tm.omega[2]
    best = math.inf
    for t_scaled in np.linspace(1.0, 3.0, 41)[1:]:
        r3 = min_mode3(problem, float(t_scaled))
        if r3 is None:
            continue
        amp = tm.mode_tip[2] * r3 / wd3
        wait = max(0.0, math.log(amp / tol) / sigma3) if amp > 0 else 0.0
        best = min(best, t_scaled * problem.t_ref + wait)
        if t_scaled * problem.t_ref >= best:
            break  # a longer move cannot fire sooner
    return best, problem.t_ref


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pattern", default="flat")
    ap.add_argument("--legs", type=int, default=0, help="the first N legs only (0: all)")
    ap.add_argument("--n", type=int, default=48, help="intervals of the bound's grid")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    robot = paper_robot()
    pattern = read_pattern(ROOT / "examples" / f"{args.pattern}_panel.json")
    res = plan(PlanRequest.for_robot(robot, pattern, options=PlanOptions(time_limit_s=3600)),
               robot, vmap=default_map())
    moves = [s.move for s in res.trajectory.segments if isinstance(s, MoveSegment)]
    legs = len(res.holes) if not args.legs else min(args.legs, len(res.holes))
    ocp, bound, floor = [], [], []
    for k in range(legs):
        h = res.holes[k]
        state = res.trajectory.segments[2 * k].departure_state
        req = replace(moves[k].request, current_state=state)
        b, t_r = leg_bound(req, args.n)
        ocp.append(moves[k].duration + (h.fire_s - h.arrival_s))
        bound.append(b)
        floor.append(t_r)
    ocp, bound, floor = (np.array(v) for v in (ocp, bound, floor))
    riveting = res.summary.riveting_time_s
    print(f"{args.pattern}: {legs} legs; per leg median [s]: OCP T + tau {np.median(ocp):.4f}, "
          f"lower bound {np.median(bound):.4f}, ruckig T_r {np.median(floor):.4f}")
    print(f"sums [s]: OCP {ocp.sum():.2f}, bound {bound.sum():.2f}, floor {floor.sum():.2f}; "
          f"OCP / bound {ocp.sum() / bound.sum():.3f}; legs where the OCP is within 2 % of the "
          f"bound: {np.mean(ocp <= bound * 1.02):.0%}")
    if legs == len(res.holes):
        rest = res.summary.cycle_time_s - ocp.sum()  # riveting and the way back
        print(f"cycle: OCP {res.summary.cycle_time_s:.1f} s; the bound allows at best "
              f"{rest + bound.sum():.1f} s = {(rest + bound.sum()) / (rest + floor.sum()):.3f}x "
              f"the floor ({rest + floor.sum():.1f} s; riveting {riveting:.1f} s)")


if __name__ == "__main__":
    main()
