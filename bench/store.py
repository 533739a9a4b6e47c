"""The plan store's trajectory blob: encode and decode times and sizes (prints figures).

Plans the service bench's grid patterns (bench/service.py: the flat example's frame and
extent) in process with the OCP, then times `app.store.encode_trajectory` and
`decode_trajectory` on each plan's trajectory (median of --repeats) and prints the blob's
size. What the service adds to a plan's answer is mostly the encoding (bench/service.py's
"service p50" column).

Usage: python bench/store.py [--holes 100,500] [--repeats 5]
(`PYTHONPATH=TREE python bench/store.py` in a worktree of an earlier commit times its store.)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from functools import partial
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from service import grid_pattern  # noqa: E402 -- the service bench's patterns

from app.store import decode_trajectory, encode_trajectory  # noqa: E402
from dynamics.robot import paper_robot  # noqa: E402
from dynamics.vibration_map import default_map  # noqa: E402
from planner.leg_pool import shutdown_pool  # noqa: E402
from planner.pattern import pattern_from_dict  # noqa: E402
from planner.plan import plan  # noqa: E402
from planner.request import PlanRequest  # noqa: E402


def median_s(f, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--holes", default="100,500", help="comma-separated pattern sizes")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    robot, vmap = paper_robot(), default_map()
    print(f"{'holes':>6} {'segments':>9} {'blob [MB]':>10} {'encode [ms]':>12} "
          f"{'decode [ms]':>12}")
    try:
        for n in (int(h) for h in args.holes.split(",")):
            body = grid_pattern(n, "ocp")
            req = PlanRequest.for_robot(robot, pattern_from_dict(
                {k: v for k, v in body.items() if k != "options"}))
            res = plan(req, robot, vmap)
            blob = encode_trajectory(res.trajectory, req.limits)
            enc = median_s(partial(encode_trajectory, res.trajectory, req.limits), args.repeats)
            dec = median_s(partial(decode_trajectory, blob), args.repeats)
            print(f"{n:>6} {len(res.trajectory.segments):>9} {len(blob) / 1e6:>10.3f} "
                  f"{enc * 1e3:>12.1f} {dec * 1e3:>12.1f}", flush=True)
    finally:
        shutdown_pool()


if __name__ == "__main__":
    main()
