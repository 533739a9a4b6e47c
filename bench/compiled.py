"""Compiled against interpreted OCP NLPs (planner/motion/compiled.py), on a plan's own legs.

The legs a plan sends to the OCP (the 100-hole grid of bench/plan.py, or an example panel)
are captured by planning it once in this process, then planned again one after another,
compiled and interpreted alternating leg by leg, `--repeats` times: per mode the sum over the
legs of each leg's least CPU time (and of its median), the ratio, and the sum of the legs'
arrival-to-ready times (the moves must be the same). Alternating leg by leg and taking each
leg's least time keeps this machine's drift (a factor of two within an hour) out of the ratio.
Only the NLPs alternate: the rigid-body functions (dynamics/compiled_code.py) are loaded once
per process, while the legs are captured, compiled in every mode when the solver directory
has them, so the ratio is the NLPs' alone.

Run `rivetplan solvers compile` first (the compiled mode needs the libraries). With `--mode
compiled` or `--mode interpreted` it plans the legs once in that mode only, inside
functools.reduce, so that an instruction count can be taken of the legs alone:
    valgrind --tool=callgrind --collect-atstart=no --toggle-collect=functools_reduce \\
        python bench/compiled.py --pattern flat --legs 30 --mode compiled

Usage: python bench/compiled.py [--pattern grid100|flat|curved] [--legs N] [--repeats 3]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import planner.leg_pool as leg_pool
import planner.plan as plan_module
from dynamics.robot import paper_robot
from dynamics.vibration_map import default_map
from planner.motion import OcpBackend
from planner.motion import compiled as compiled_nlp
from planner.motion.ocp_problem import _MODELS
from planner.pattern import pattern_from_dict
from planner.request import PlanOptions, PlanRequest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plan import EXAMPLES, grid_pattern  # noqa: E402 -- bench/plan.py's patterns

NOWHERE = "/nonexistent/rivetplan-solvers"  # a solver directory that is not there


def capture(pattern: dict, robot, vmap) -> list:
    """The MoveRequests of every leg the plan of `pattern` plans (re-plans included), in order."""
    legs = []
    original = leg_pool.plan_move

    def recording(request, backend="ocp"):
        legs.append(request)
        return original(request, backend=backend)

    saved = leg_pool.PARALLEL_MIN_LEGS
    leg_pool.plan_move, leg_pool.PARALLEL_MIN_LEGS = recording, 10**9  # in process
    try:
        plan_module.plan(PlanRequest.for_robot(robot, pattern_from_dict(pattern),
                                               options=PlanOptions(timing="ocp")), robot, vmap)
    finally:
        leg_pool.plan_move, leg_pool.PARALLEL_MIN_LEGS = original, saved
    return legs


def models(mode: str, backend: OcpBackend, robot, leg) -> dict:
    """This process's NLPs built in `mode` (compiled: from the solver directory)."""
    saved = os.environ.get(compiled_nlp.ENV)
    if mode == "interpreted":
        os.environ[compiled_nlp.ENV] = NOWHERE
    try:
        _MODELS.clear()
        backend.prepare(robot)
        backend.plan(leg)  # and whatever else a leg builds
        print(f"{mode:11s} {backend.compiled_summary(robot)}")
    finally:
        if saved is None:
            os.environ.pop(compiled_nlp.ENV, None)
        else:
            os.environ[compiled_nlp.ENV] = saved
    return dict(_MODELS)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pattern", default="grid100", choices=("grid100", "flat", "curved"))
    ap.add_argument("--legs", type=int, default=0, help="the first N legs (0: all)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mode", default="both", choices=("both", "compiled", "interpreted"))
    args = ap.parse_args()
    robot, vmap = paper_robot(), default_map()
    pattern = (grid_pattern(100) if args.pattern == "grid100" else
               json.loads((EXAMPLES / f"{args.pattern}_panel.json").read_text()))
    legs = capture(pattern, robot, vmap)
    legs = legs[: args.legs] if args.legs > 0 else legs
    backend = OcpBackend()
    if args.mode != "both":
        if args.mode == "interpreted":
            os.environ[compiled_nlp.ENV] = NOWHERE
        built = models(args.mode, backend, robot, legs[0])
        _MODELS.clear()
        _MODELS.update(built)
        ready = functools.reduce(lambda acc, leg: acc + backend.plan(leg).settle_time(), legs,
                                 0.0)
        print(f"{args.pattern}: {len(legs)} legs, {args.mode}, arrival-to-ready sum {ready:.6f} s")
        return
    built = {mode: models(mode, backend, robot, legs[0]) for mode in ("compiled", "interpreted")}
    cpu = {mode: np.full((args.repeats, len(legs)), np.inf) for mode in built}
    ready = dict.fromkeys(built, 0.0)
    for rep in range(args.repeats):
        for i, leg in enumerate(legs):
            for mode, nlps in built.items():
                _MODELS.clear()
                _MODELS.update(nlps)
                t0 = time.process_time()
                move = backend.plan(leg)
                cpu[mode][rep, i] = time.process_time() - t0
                if rep == 0:
                    ready[mode] += move.settle_time()
    print(f"{args.pattern}: {len(legs)} legs, {args.repeats} repeats, alternating leg by leg")
    for mode in built:
        print(f"  {mode:11s} CPU: sum of per-leg least {cpu[mode].min(0).sum():7.3f} s, of "
              f"medians {np.median(cpu[mode], 0).sum():7.3f} s; arrival-to-ready sum "
              f"{ready[mode]:.6f} s")
    print(f"  compiled / interpreted (least): "
          f"{cpu['compiled'].min(0).sum() / cpu['interpreted'].min(0).sum():.3f}")


if __name__ == "__main__":
    main()
