"""Exact riveting response (modal superposition) against the paper's RK45 (ode45), same poses.

Prints the time per pose of each, the speed-up, and the largest relative difference of the
peaks (3 joints + tip) over the RK45 sample. Usage: python bench/response.py [--rk45-poses 10]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from dynamics.impact import Gun
from dynamics.reference import rk45_impact_response
from dynamics.response import impact_response
from dynamics.robot import paper_robot


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=10_000)
    ap.add_argument("--rk45-poses", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    robot, gun = paper_robot(), Gun()
    q = np.random.default_rng(2026).uniform(-np.pi, np.pi, (args.poses, 3))
    impact_response(robot, q[:100], gun)  # warm-up (imports, caches)
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        exact = impact_response(robot, q, gun)
        times.append(time.perf_counter() - t0)
    exact_per_pose = statistics.median(times) / args.poses
    rk_times, rel = [], []
    for i in range(args.rk45_poses):
        t0 = time.perf_counter()
        peak_j, peak_tip = rk45_impact_response(robot, q[i], gun, rtol=1e-9, atol=1e-12)
        rk_times.append(time.perf_counter() - t0)
        ref = np.r_[peak_j, peak_tip]
        got = np.r_[exact.peak_deflection[i], exact.peak_tip_deflection[i]]
        rel.append(np.max(np.abs(got / ref - 1)))
    rk_per_pose = statistics.median(rk_times)
    print(f"poses (exact, vectorised)        {args.poses}")
    print(f"exact time per pose (median of {args.repeats})  {exact_per_pose * 1e6:.1f} us")
    print(f"RK45 time per pose (median of {args.rk45_poses})  {rk_per_pose * 1e3:.1f} ms "
          f"(rtol 1e-9, atol 1e-12, max step {gun.pulse_width_s / 10 * 1e3:.1f} ms)")
    print(f"speed-up per pose                {rk_per_pose / exact_per_pose:.0f}x")
    print(f"max relative peak difference     {max(rel):.2e}")


if __name__ == "__main__":
    main()
