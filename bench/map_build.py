"""Benchmark the vibration-map build and look-up (prints figures; never run as a test).

1. Wall time of the 10 deg map (46,656 poses; best and median of --repeat builds, with the
   process pool and in one process) and of the 5 deg map (373,248 poses).
2. RK45 (the paper's method, dynamics.reference) on a sample of the same grid poses: its time
   per pose, its extrapolated time for the whole maps and the ratio to the build; and the
   accuracy of the built peaks against it.
3. The built peaks against the generic exact response (dynamics.response.impact_response,
   every pose on its own) on sampled grid poses.
4. The error of `VibrationMap.lookup` (linear and cubic) against the exact response at 1000
   random poses between grid points: how far the planner may trust the map alone.

Usage: ``python bench/map_build.py [--repeat 3] [--rk45-poses 10] [--skip-5deg] [--profile]``
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import statistics
import time

import numpy as np

from dynamics.impact import Gun
from dynamics.map_build import default_workers
from dynamics.reference import rk45_impact_response
from dynamics.response import impact_response
from dynamics.robot import paper_robot
from dynamics.vibration_map import MapGrid, build_map

ACCEPT_10_S, ACCEPT_5_S, ACCEPT_RK45 = 3.0, 30.0, 1e-6


def _timed_build(robot, gun, grid, workers):
    start, cpu = time.perf_counter(), time.process_time()
    vmap = build_map(robot, gun, grid, workers=workers)
    return vmap, time.perf_counter() - start, time.process_time() - cpu


def _relative(got, want, floor):
    """|got - want| / want, elementwise, where want > floor."""
    keep = want > floor
    return np.abs(got[keep] - want[keep]) / want[keep]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--rk45-poses", type=int, default=10)
    parser.add_argument("--lookup-poses", type=int, default=1000)
    parser.add_argument("--skip-5deg", action="store_true")
    parser.add_argument("--profile", action="store_true", help="cProfile one serial 10 deg build")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    robot, gun = paper_robot(), Gun()
    rng = np.random.default_rng(args.seed)
    workers = default_workers()
    print(
        f"machine: {os.cpu_count()} cores, {workers} usable; load average at start "
        f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )

    # 1. builds ----------------------------------------------------------------------------
    grid10 = MapGrid.from_step_deg(10.0)
    build_map(robot, gun, MapGrid((2, 4, 4)), workers=1)  # warm up (first-call costs)
    pooled, serial = [], []
    for _ in range(args.repeat):
        vmap, wall, _ = _timed_build(robot, gun, grid10, workers)
        pooled.append(wall)
        _, wall1, cpu1 = _timed_build(robot, gun, grid10, 1)
        serial.append((wall1, cpu1))
    best10 = min(pooled)
    print("\n10 deg map, 36^3 = 46,656 poses (1,296 (q2, q3) pairs x 36 load cases)")
    print(
        f"  {workers} processes: best {best10:.2f} s, median {statistics.median(pooled):.2f} s "
        f"of {args.repeat} ({1e6 * best10 / grid10.n_poses:.1f} us/pose wall)"
    )
    w1 = min(s[0] for s in serial)
    print(
        f"  1 process:   best {w1:.2f} s wall, {min(s[1] for s in serial):.2f} s CPU "
        f"({1e6 * w1 / grid10.n_poses:.1f} us/pose)"
    )
    t5 = map5 = None
    if not args.skip_5deg:
        grid5 = MapGrid.from_step_deg(5.0)
        map5, t5, _ = _timed_build(robot, gun, grid5, workers)
        print(
            f"5 deg map, 72^3 = 373,248 poses, {workers} processes: {t5:.2f} s "
            f"({1e6 * t5 / grid5.n_poses:.1f} us/pose)"
        )

    # 2. RK45 on sampled grid poses ----------------------------------------------------------
    idx = rng.integers(0, 36, (args.rk45_poses, 3))
    q = idx * grid10.step_rad
    start = time.perf_counter()
    rk = [rk45_impact_response(robot, qi, gun) for qi in q]
    per_pose = (time.perf_counter() - start) / len(q)
    rk_joints = np.array([r[0] for r in rk])
    rk_tip = np.array([r[1] for r in rk])
    built_joints = vmap.peak_deflection[tuple(idx.T)]
    built_tip = vmap.peak_tip_deflection[tuple(idx.T)]
    floor = 1e-9 * vmap.peak_deflection.max(axis=(0, 1, 2))
    err_j = _relative(built_joints, rk_joints, floor)
    err_t = _relative(built_tip, rk_tip, 1e-9 * vmap.peak_tip_deflection.max())
    print(f"\nRK45 (rtol 1e-9) on {len(q)} grid poses of the 10 deg map: {per_pose:.3f} s/pose")
    print(
        f"  extrapolated: 10 deg map {per_pose * grid10.n_poses / 3600:.1f} h "
        f"= {per_pose * grid10.n_poses / best10:,.0f} x the build"
    )
    if t5 is not None:
        print(
            f"                5 deg map {per_pose * grid5.n_poses / 3600:.1f} h "
            f"= {per_pose * grid5.n_poses / t5:,.0f} x the build"
        )
    skipped = built_joints.size - err_j.size
    print(
        f"  built peaks vs RK45, max relative: joints {err_j.max():.2e} ({err_j.size} values"
        f"{f'; {skipped} of no physical size skipped' if skipped else ''}), "
        f"tip {err_t.max():.2e}"
    )

    # 3. against the generic exact response ---------------------------------------------------
    idx = rng.integers(0, 36, (3000, 3))
    exact = impact_response(robot, idx * grid10.step_rad, gun)
    ej = _relative(vmap.peak_deflection[tuple(idx.T)], exact.peak_deflection, floor)
    tip_floor = 1e-9 * vmap.peak_tip_deflection.max()
    et = _relative(vmap.peak_tip_deflection[tuple(idx.T)], exact.peak_tip_deflection, tip_floor)
    print(
        f"built peaks vs impact_response on 3000 grid poses, max relative: joints {ej.max():.1e},"
        f" tip {et.max():.1e}"
    )

    # 4. look-up between grid points ----------------------------------------------------------
    q = rng.uniform(0, 2 * np.pi, (args.lookup_poses, 3))
    exact = impact_response(robot, q, gun)
    print(
        f"\nlookup at {len(q)} random poses between grid points vs the exact response "
        "(relative error: median / 95th percentile)"
    )
    print(
        f"  {'':18}{'tip deflection':>22}{'joint deflections*':>22}{'frequencies':>22}{'time':>12}"
    )
    maps = [("10 deg", vmap)] + ([("5 deg", map5)] if map5 is not None else [])
    for label, m in maps:
        for order in (1, 3):
            m.lookup(q[:2], order)  # spline coefficients on first use
            start = time.perf_counter()
            got = m.lookup(q, order)
            dt = time.perf_counter() - start
            tip = (
                np.abs(got.peak_tip_deflection - exact.peak_tip_deflection)
                / exact.peak_tip_deflection
            )
            joints = np.linalg.norm(got.peak_deflection - exact.peak_deflection, axis=1)
            joints = joints / np.linalg.norm(exact.peak_deflection, axis=1)
            freq = (
                np.abs(got.natural_frequencies_hz - exact.natural_frequencies_hz)
                / exact.natural_frequencies_hz
            ).max(axis=1)
            cells = [
                f"{np.median(e):.3f} / {np.percentile(e, 95):.3f}" for e in (tip, joints, freq)
            ]
            print(
                f"  {label}, order {order}".ljust(20)
                + "".join(c.rjust(22) for c in cells)
                + f"{1e6 * dt / len(q):9.1f} us/pose"
            )
    print("  * |delta_lookup - delta| / |delta| over the three joints")

    # acceptance ----------------------------------------------------------------------------------
    print("\nacceptance")
    print(
        f"  10 deg map <= {ACCEPT_10_S:g} s wall: {best10:.2f} s "
        f"{'PASS' if best10 <= ACCEPT_10_S else 'FAIL'}"
    )
    worst = max(err_j.max(), err_t.max())
    print(
        f"  peaks within {ACCEPT_RK45:g} of RK45: {worst:.1e} "
        f"{'PASS' if worst <= ACCEPT_RK45 else 'FAIL'}"
    )
    if t5 is not None:
        print(
            f"  5 deg map <= {ACCEPT_5_S:g} s wall: {t5:.2f} s "
            f"{'PASS' if t5 <= ACCEPT_5_S else 'FAIL'}"
        )
    print(
        f"  load average at the end {', '.join(f'{x:.2f}' for x in os.getloadavg())} "
        "(other work on the machine slows every figure above)"
    )

    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        build_map(robot, gun, grid10, workers=1)
        prof.disable()
        out = io.StringIO()
        pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(12)
        print("\ncProfile, one serial 10 deg build (by own time):")
        print("\n".join(out.getvalue().splitlines()[6:22]))


if __name__ == "__main__":
    main()
