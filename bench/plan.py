"""Whole plans: wall time per stage and in all, per backend; output size per format at 250 Hz.

Patterns: the two examples, a 100-hole and a 1000-hole flat grid at 25 mm pitch in front of
the robot (made here, seeded by nothing: a fixed grid). Usage:
    python bench/plan.py [--backends ocp ruckig toppra] [--repeats 3] [--skip-1000]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

from dynamics.robot import paper_robot
from dynamics.vibration_map import default_map
from planner.export import write
from planner.motion import OcpBackend
from planner.pattern import pattern_from_dict
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def grid_pattern(n: int) -> dict:
    """n holes on a flat vertical panel 0.7 m ahead, 25 mm pitch, rows of 40 (push along +x)."""
    cols = min(n, 40)
    rows = math.ceil(n / cols)
    holes = []
    for k in range(n):
        r, c = divmod(k, cols)
        y = (c - (cols - 1) / 2) * 0.025
        z = (r - (rows - 1) / 2) * 0.025
        holes.append({"id": f"g{k:04d}", "position": [0.7, y, z], "normal": [1.0, 0.0, 0.0]})
    return {"holes": holes}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--backends", nargs="+", default=["ocp", "ruckig", "toppra"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-1000", action="store_true")
    args = ap.parse_args()
    robot, vmap = paper_robot(), default_map()
    patterns = {
        "flat_panel": json.loads((EXAMPLES / "flat_panel.json").read_text()),
        "curved_panel": json.loads((EXAMPLES / "curved_panel.json").read_text()),
        "grid_100": grid_pattern(100),
    }
    if not args.skip_1000:
        patterns["grid_1000"] = grid_pattern(1000)
    # warm-up: imports, solver builds, the process pool
    plan(PlanRequest.for_robot(robot, pattern_from_dict(grid_pattern(60))), robot, vmap)
    print(OcpBackend().compiled_summary(robot))  # planner/motion/compiled.py
    stages = ("verdicts", "ordering", "moves", "dwell", "validation")
    print(f"{'pattern':13s} {'backend':7s} {'holes':>5s} {'planned':>7s} "
          + " ".join(f"{s:>10s}" for s in stages) + f" {'total s':>8s} {'cycle s':>8s}")
    last = {}
    for name, obj in patterns.items():
        pattern = pattern_from_dict(obj)
        for backend in args.backends:
            req = PlanRequest.for_robot(robot, pattern, options=PlanOptions(timing=backend))
            walls, results = [], []
            for _ in range(args.repeats if len(pattern) <= 300 else 1):
                t0 = time.perf_counter()
                res = plan(req, robot, vmap)
                walls.append(time.perf_counter() - t0)
                results.append(res)
            res = results[walls.index(statistics.median_low(walls))]
            print(f"{name:13s} {backend:7s} {len(pattern):5d} {res.summary.n_planned:7d} "
                  + " ".join(f"{res.stage_times_s[s]:10.3f}" for s in stages)
                  + f" {statistics.median(walls):8.3f} {res.summary.cycle_time_s:8.1f}")
            last[(name, backend)] = res
    print("\noutput size at 250 Hz (bytes; the plan timed by the first backend)")
    for name in patterns:
        res = last[(name, args.backends[0])]
        traj = res.trajectory.sample(250.0)
        sizes = {fmt: len(write(traj, fmt)) for fmt in ("json", "csv", "joint_trajectory")}
        print(f"{name:13s} samples {len(traj):7d}  " + "  ".join(
            f"{k} {v:>11,d}" for k, v in sizes.items()))


if __name__ == "__main__":
    main()
