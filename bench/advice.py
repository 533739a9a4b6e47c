"""Placement advice: candidate throughput on the flat example, and its before / after.

1. `advise_placement` on examples/flat_panel.json (243 holes) over the default region
   (9 x 9 x 9 x 3 = 2187 candidate frames), `--repeats` times: wall time per stage and in all,
   and candidate frames x holes per second (median).
2. The example's own frame against the advised one, each planned in full with `planner.plan`
   (`--timing`, default the OCP): holes per class, worst peak tip deflection, the planned cycle,
   the plan's warnings, and the advice's objective for both.
3. The blow-rate sweep of the same example (default 20-40 Hz, 81 rates): its wall time.

Usage: python bench/advice.py [--repeats 3] [--timing ocp|ruckig|toppra]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

from dynamics.robot import paper_robot
from dynamics.vibration_map import default_map
from planner.advice.blow_rate import advise_blow_rate
from planner.advice.placement import advise_placement, objective_value
from planner.advice.region import SearchRegion
from planner.pattern import pattern_from_dict
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _row(label, c, planned, advice) -> str:
    s = planned.summary
    j_planned = objective_value(c.mean_peak_m, c.worst_peak_m, s.cycle_time_s,
                                advice.n_holes * planned.request.pattern.gun.duration_s,
                                advice.thresholds, advice.weights)
    counts = " ".join(f"{k[:4]} {v:3d}" for k, v in c.holes_per_class.items())
    return (f"{label:8s} {counts} | worst {c.worst_peak_m * 1e3:6.3f} mm | estimate "
            f"{c.cycle_estimate_s:6.1f} s | planned {s.n_planned:3d} holes, cycle "
            f"{s.cycle_time_s:6.1f} s (moves {s.motion_time_s:5.1f}, settle "
            f"{s.cycle_time_s - s.motion_time_s - s.riveting_time_s:5.1f}) | worst planned "
            f"{s.max_tip_deflection_m * 1e3:6.3f} mm | warnings {len(s.warnings)} | J "
            f"{c.objective:.4f} (with the planned cycle {j_planned:.4f})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--timing", default="ocp")
    ap.add_argument("--time-limit-s", type=float, default=600.0,
                    help="each full plan's time limit (default 600 s: a bench, not a service)")
    args = ap.parse_args()
    robot, vmap = paper_robot(), default_map()
    pattern = pattern_from_dict(json.loads((EXAMPLES / "flat_panel.json").read_text()))
    region = SearchRegion()
    advise_placement(robot, pattern, SearchRegion(counts=(2, 2, 2, 1)), vmap, n_confirm=1)
    walls, runs = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        runs.append(advise_placement(robot, pattern, region, vmap))
        walls.append(time.perf_counter() - t0)
    advice = runs[walls.index(statistics.median_low(walls))]
    n = advice.n_candidates * advice.n_holes
    print(f"placement: {advice.n_candidates} candidate frames x {advice.n_holes} holes "
          f"({advice.screening} screening), {args.repeats} runs")
    print("  wall per run [s]: " + ", ".join(f"{w:.2f}" for w in walls)
          + f"; median {statistics.median(walls):.2f} s")
    print("  stages of the median run [s]: "
          + ", ".join(f"{k} {v:.2f}" for k, v in advice.timings.items()))
    print(f"  throughput {advice.n_candidates / statistics.median(walls):.0f} frames/s, "
          f"{n / statistics.median(walls):,.0f} frame-holes/s")

    opts = PlanOptions(timing=args.timing, time_limit_s=args.time_limit_s)
    before = plan(PlanRequest.for_robot(robot, pattern, options=opts), robot, vmap)
    after = plan(PlanRequest.for_robot(robot, replace(pattern, frame=advice.best.frame),
                                       options=opts), robot, vmap)
    b = advice.best.frame
    print(f"\nflat example, planned in full ({args.timing}); advised frame translation "
          f"{[round(float(x), 4) for x in b.translation]} m, rpy "
          f"{[round(float(x), 4) for x in b.rpy]} rad")
    print(_row("before", advice.current, before, advice))
    print(_row("after", advice.best, after, advice))
    for w in before.summary.warnings + after.summary.warnings:
        print(f"  warning: {w[:160]}...")

    t0 = time.perf_counter()
    rate = advise_blow_rate(robot, pattern, vmap=vmap)
    print(f"\nblow rate: {len(rate.hole_ids)} holes x {rate.rates_hz.size} rates in "
          f"{time.perf_counter() - t0:.2f} s; best {rate.best_hz:.3f} Hz, worst peak "
          f"{rate.best_worst_m * 1e3:.3f} mm against {rate.requested_worst_m * 1e3:.3f} mm at "
          f"{rate.requested_hz:g} Hz")


if __name__ == "__main__":
    main()
