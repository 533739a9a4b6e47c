"""Plans replayed on models drawn from an uncertainty band, the motion fixed.

A real cell's stiffness and damping differ from the model's, and cancelling vibration depends
on phase. Each method plans the pattern once with the nominal model; then `planner.band.replay`
carries the plan's fixed motion through N models drawn uniformly from the band (default:
stiffness +-5 % per joint, zeta 0.015-0.03), each with its own modes along every move and its
own ringing of the blows. Methods: the robust OCP (planned with the band, plan option
`robust`: each move bounds its residual in the band's edge models too, `Band.ocp_models`, and
each hole fires when the band's `Band.firing_models` -- the nominal model, the 16 corners and
the stiffness grid's inner points at the lowest damping -- are all below the tolerance),
the nominal OCP (cancelling the carried ringing), the OCP from rest (first round), ruckig +
wait, ZVD on modes 1 and 2 + wait, EI at the mean of modes 1-2 + wait. Every method but the
robust OCP is planned nominally and shown with the nominal firing rule and with the band's
worst-case firing rule (its motion fixed, each hole fires when every one of the firing models
is below the tolerance: what `robust` gives these methods).

Printed per method and rule: the planned cycle; the fraction of firings (holes x drawn models)
whose tip envelope is above the tolerance at the planned fire time; and the cycle a
sensor-gated cell would run (each hole fires when the true envelope falls below the
tolerance), its mean over the draws.

Usage: python bench/robust.py [--pattern flat] [--holes 243] [--draws 200] [--seed 5]
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dynamics.robot import paper_robot
from dynamics.vibration_map import default_map
from planner.band import Band, replay
from planner.pattern import read_pattern
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest
from planner.trajectory import MoveSegment

ROOT = Path(__file__).resolve().parents[1]
METHODS = {
    "ocp_robust": {"timing": "ocp"},  # planned with the band (plan option `robust`)
    "ocp": {"timing": "ocp"},
    "ocp_rest": {"timing": "ocp", "cancel_ringing": False},
    "ruckig": {"timing": "ruckig"},
    "zvd_two": {"timing": "zvd_two"},
    "ei_mean": {"timing": "ei_mean"},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pattern", default="flat")
    ap.add_argument("--holes", type=int, default=0, help="the first N holes only (0: all)")
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--methods", default=",".join(METHODS))
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    robot = paper_robot()
    pattern = read_pattern(ROOT / "examples" / f"{args.pattern}_panel.json")
    if args.holes:
        pattern = replace(pattern, holes=pattern.holes[: args.holes])
    band = Band()
    zetas, stiff = band.draws(robot, args.draws, args.seed)
    tol = PlanOptions().settle_tolerance_m
    print(f"{args.pattern}: {len(pattern.holes)} holes, {args.draws} models drawn from the band "
          f"(stiffness +-{band.stiffness_rel:.0%} per joint, zeta {band.zeta_min}-"
          f"{band.zeta_max}), tolerance {tol * 1e3:.2f} mm")
    print(f"{'method':10} {'rule':8} {'planned cycle':>14} {'fired above tol':>16} "
          f"{'gated cycle':>12} {'plan s':>7} {'replay s':>9}")
    corner_z, corner_k = band.firing_models(robot, pattern.gun.damping_ratio)
    for name in args.methods.split(","):
        robust_ocp = name == "ocp_robust"
        opts = PlanOptions(time_limit_s=3600, robust=band if robust_ocp else None,
                           **METHODS[name])
        t0 = time.perf_counter()
        res = plan(PlanRequest.for_robot(robot, pattern, options=opts), robot,
                   vmap=default_map())
        t_plan = time.perf_counter() - t0
        moves = [s.move for s in res.trajectory.segments if isinstance(s, MoveSegment)]
        configs = np.array([h.verdict.q for h in res.holes])
        dirs = np.array([h.verdict.push_direction for h in res.holes])
        waits = np.array([h.fire_s - h.arrival_s for h in res.holes])
        # the nominal plan's motion with the band's worst-case firing rule: each hole fires
        # when every one of `Band.firing_models` is below the tolerance (what the plan
        # option `robust` does for every method but the OCP, which also plans for the band)
        rules = [("robust", waits, res.summary.cycle_time_s)] if robust_ocp else [
            ("nominal", waits, res.summary.cycle_time_s)]
        if not robust_ocp:
            worst = replay(robot, moves, configs, dirs, pattern.gun, corner_z, corner_k, tol)
            rules.append(("robust", worst.settle_s, worst.cycle_s))
        t0 = time.perf_counter()
        gated = [replay(robot, moves, configs, dirs, pattern.gun, zetas[i:i + 1],
                        stiff[i:i + 1], tol).cycle_s for i in range(args.draws)]
        for rule, w, cycle in rules:
            at_plan = replay(robot, moves, configs, dirs, pattern.gun, zetas, stiff, tol, w)
            above = float(np.mean(at_plan.envelope_at_fire > tol * (1 + 1e-9)))
            t_rep = time.perf_counter() - t0
            print(f"{name:10} {rule:8} {cycle:14.1f} {above:16.3f} "
                  f"{np.mean(gated):12.1f} {t_plan:7.1f} {t_rep:9.1f}", flush=True)
        if robust_ocp:
            fb = sum("fallback" in m.status for m in moves)
            print(f"{'':10} robust OCP: {fb} of {len(moves)} moves fell back to ZVD; legs "
                  f"re-planned {res.stage_times_s.get('legs_replanned')}", flush=True)

if __name__ == "__main__":
    main()
