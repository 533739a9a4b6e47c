"""Where a panel's cycle goes, per method: moving, settling (the wait before the first blow)
and riveting, against the floor.

The floor is the blow trains plus ruckig's time-optimal rest-to-rest moves (velocity,
acceleration and jerk limits only) between the poses each plan rivets at. Methods:
  ocp        -- the default: every move starts in the ringing the last rivet left and cancels it
  ocp_rest   -- the first round's OCP: moves planned from rest, the ringing waited out
  ruckig     -- ruckig's time-optimal moves + wait
  zvd        -- ruckig shaped by a ZVD shaper (mode 1) + wait
  zvd_two    -- ruckig shaped by ZVD on modes 1 and 2 in series + wait
  ruckig_jerk-- ruckig with the jerk limit tuned per move + wait
"fire max" is the largest tip envelope at a first blow when the plan is replayed, motion and
fire times fixed, by `planner.band.replay` with the nominal model (must be <= 0.05 mm).
Usage: python bench/cycle.py [--patterns grid100,curved,flat] [--methods ...]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import numpy as np

from dynamics.robot import paper_robot
from dynamics.vibration_map import default_map
from planner.band import replay
from planner.motion.ruckig_backend import ruckig_profile
from planner.pattern import pattern_from_dict, read_pattern
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest
from planner.trajectory import MoveSegment

ROOT = Path(__file__).resolve().parents[1]
METHODS = {
    "ocp": {"timing": "ocp"},
    "ocp_rest": {"timing": "ocp", "cancel_ringing": False},
    "ruckig": {"timing": "ruckig"},
    "zvd": {"timing": "zvd"},
    "zvd_two": {"timing": "zvd_two"},
    "ruckig_jerk": {"timing": "ruckig_jerk"},
}


def _pattern(name: str):
    if name == "grid100":  # bench/plan.py's grid
        spec = importlib.util.spec_from_file_location("bench_plan", ROOT / "bench" / "plan.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return pattern_from_dict(mod.grid_pattern(100))
    return read_pattern(ROOT / "examples" / f"{name}_panel.json")


def floor_s(result) -> float:
    """Blow trains + ruckig's time-optimal moves between the plan's riveted poses, [s]."""
    lim = result.request.limits
    poses = [np.asarray(result.request.start_q)] + [h.verdict.q for h in result.holes]
    moves = sum(ruckig_profile(a, b, lim.velocity, lim.acceleration, lim.jerk).duration
                for a, b in zip(poses[:-1], poses[1:], strict=True))
    return moves + sum(h.departure_s - h.fire_s for h in result.holes)


def fire_max(result, robot, gun) -> float:
    """The largest tip envelope at any first blow [m], the plan's motion and fire times
    replayed by `planner.band.replay` (its own propagation loop) with the nominal model."""
    moves = [s.move for s in result.trajectory.segments if isinstance(s, MoveSegment)]
    q = np.array([h.verdict.q for h in result.holes])
    e = np.array([h.verdict.push_direction for h in result.holes])
    waits = np.array([h.fire_s - h.arrival_s for h in result.holes])
    rp = replay(robot, moves, q, e, gun, [gun.damping_ratio], [robot.stiffness],
                result.request.options.settle_tolerance_m, waits)
    return float(rp.envelope_at_fire.max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--patterns", default="grid100,curved,flat")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--json", action="store_true", help="one JSON line per run")
    args = ap.parse_args()
    robot, vmap = paper_robot(), default_map()
    print(f"{'pattern':8} {'method':12} {'cycle':>8} {'moving':>8} {'settling':>9} "
          f"{'riveting':>9} {'floor':>8} {'c/floor':>8} {'settle%':>8} {'solve':>7} "
          f"{'re-planned':>10} {'fire max':>9}")
    for pname in args.patterns.split(","):
        pattern = _pattern(pname)
        for method in args.methods.split(","):
            opts = PlanOptions(time_limit_s=3600, **METHODS[method])
            t0 = time.perf_counter()
            res = plan(PlanRequest.for_robot(robot, pattern, options=opts), robot, vmap=vmap)
            solve = time.perf_counter() - t0
            s = res.summary
            settling = sum(h.fire_s - h.arrival_s for h in res.holes)
            fl = floor_s(res)
            row = {"pattern": pname, "method": method, "cycle_s": s.cycle_time_s,
                   "moving_s": s.motion_time_s, "settling_s": settling,
                   "riveting_s": s.riveting_time_s, "floor_s": fl,
                   "cycle_over_floor": s.cycle_time_s / fl,
                   "settling_share": settling / s.cycle_time_s, "solve_s": solve,
                   "legs_replanned": res.stage_times_s.get("legs_replanned", 0),
                   "fire_max_m": fire_max(res, robot, pattern.gun)}
            if args.json:
                print(json.dumps(row))
            else:
                print(f"{pname:8} {method:12} {s.cycle_time_s:8.1f} {s.motion_time_s:8.1f} "
                      f"{settling:9.1f} {s.riveting_time_s:9.1f} {fl:8.1f} "
                      f"{s.cycle_time_s / fl:8.3f} {100 * settling / s.cycle_time_s:7.1f}% "
                      f"{solve:7.1f} {row['legs_replanned']:10d} "
                      f"{row['fire_max_m'] * 1e3:7.4f}mm", flush=True)


if __name__ == "__main__":
    main()
