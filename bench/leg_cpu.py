"""Where a plan's legs spend their CPU (prints figures): the legs of one plan, timed by part.

Plans a pattern in process and keeps its legs' requests (the `MoveRequest`s the plan sends to
its workers), then plans those legs one after another in this process, twice (the first pass
loads the solvers), and prints the second pass's CPU time (`time.process_time`) in all, per
leg status, and in the parts of a leg: the NLP's solves (IPOPT and what follows each solve),
the fine LP's search (`fire_lp.fire_sooner`) and, inside it, HiGHS, the LP's rows and each
candidate's exact arrival, the exact arrivals of the NLP's moves, and the validator. Parts
nest (the search's parts are inside the search), so the shares do not add up to 100 %. The
moves are those the plan's workers make: the parts are timed by wrapping the functions, not
by changing them.

The 100-hole pattern is the service bench's (bench/service.py); "flat" is the flat example.

Usage: python bench/leg_cpu.py [--pattern service100|flat] [--legs N]
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from service import grid_pattern  # noqa: E402 -- the service bench's patterns

import planner.leg_pool as leg_pool  # noqa: E402
import planner.motion.base as motion_base  # noqa: E402
import planner.motion.fire_lp as fire_lp  # noqa: E402
import planner.motion.ocp as ocp  # noqa: E402
import planner.motion.ocp_problem as ocp_problem  # noqa: E402
import planner.plan as plan_module  # noqa: E402
from dynamics.robot import paper_robot  # noqa: E402
from dynamics.vibration_map import default_map  # noqa: E402
from planner.motion import plan_move  # noqa: E402
from planner.pattern import pattern_from_dict  # noqa: E402
from planner.request import PlanRequest  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
# (module or class, attribute, label): the parts timed, where the legs look them up
PARTS = (
    (ocp_problem.MoveProblem, "solve", "NLP solves (IPOPT and after)"),
    (ocp, "fire_sooner", "fine LP search (fire_sooner)"),
    (fire_lp._Lp, "solve", "  HiGHS"),
    (fire_lp, "_lp_matrices", "  the LP's rows"),
    (fire_lp, "residual_of", "  candidates' exact arrival"),
    (ocp_problem, "residual_of", "NLP moves' exact arrival"),
    (motion_base, "validate_trajectory", "validator"),
)


def leg_requests(pattern: dict) -> list:
    """The MoveRequests one plan of `pattern` sends to its workers."""
    robot = paper_robot()
    kept: list = []
    moves = leg_pool.leg_moves

    def spy(requests, *args, **kwargs):
        kept.extend(requests)
        return moves(requests, *args, **kwargs)

    leg_pool.leg_moves = spy
    try:
        request = PlanRequest.for_robot(robot, pattern_from_dict(pattern))
        plan_module.plan(request, robot, default_map())
    finally:
        leg_pool.leg_moves = moves
        leg_pool.shutdown_pool()
    return kept


def timed(spent: collections.Counter, counts: collections.Counter) -> None:
    """Wrap each part so that its CPU time and calls add up in spent and counts."""
    for owner, name, label in PARTS:
        f = getattr(owner, name)

        def wrapper(*args, _f=f, _label=label, **kwargs):
            t0 = time.process_time()
            try:
                return _f(*args, **kwargs)
            finally:
                spent[_label] += time.process_time() - t0
                counts[_label] += 1

        setattr(owner, name, functools.wraps(f)(wrapper))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pattern", choices=("service100", "flat"), default="service100")
    parser.add_argument("--legs", type=int, default=0, help="the first N legs (0: all)")
    args = parser.parse_args()
    if args.pattern == "flat":
        pattern = json.loads((EXAMPLES / "flat_panel.json").read_text())
    else:
        pattern = {k: v for k, v in grid_pattern(100, "ocp").items() if k != "options"}
    requests = leg_requests(pattern)
    requests = requests[: args.legs] if args.legs else requests
    spent: collections.Counter = collections.Counter()
    counts: collections.Counter = collections.Counter()
    timed(spent, counts)
    by_status: dict = collections.defaultdict(list)
    for rep in range(2):
        spent.clear()
        counts.clear()
        t_all = time.process_time()
        for req in requests:
            t0 = time.process_time()
            move = plan_move(req)
            if rep:
                by_status[move.status].append(time.process_time() - t0)
        total = time.process_time() - t_all
    print(f"{args.pattern}: {len(requests)} legs, {total:.3f} s of CPU "
          f"({1e3 * total / len(requests):.1f} ms a leg), planned one after another")
    for status, times in sorted(by_status.items()):
        print(f"  {status}: {len(times)} legs, {1e3 * sum(times) / len(times):.1f} ms a leg")
    for _, _, label in PARTS:
        print(f"{label:34s} {spent[label]:7.3f} s {100 * spent[label] / total:5.1f} %  "
              f"{counts[label]:5d} calls")


if __name__ == "__main__":
    main()
