"""Identification bench (issue 16's acceptance figure): 50 seeded truths whose stiffnesses differ
by up to +-25 % per joint from the paper's and whose zeta lies in [0.01, 0.04]; for each, eight
poses (dynamics.identify_poses.ACCEPTANCE_POSES) of 2 s records at 1 kHz with 30 dB SNR and
the gun's blows, simulated exactly; the fit is told none of the truth (it starts from the
paper robot and zeta = 0.02). Prints the error distribution and the time of each identification.

    nice python bench/identify.py [--truths 50] [--seed 0]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from dynamics.identify import calibrate
from dynamics.identify_poses import acceptance_records, pose_conditioning
from dynamics.modal import modal_analysis
from dynamics.robot import paper_robot


def truth(rng) -> tuple:
    base = paper_robot()
    k = base.stiffness * rng.uniform(0.75, 1.25, 3)
    return replace(base, name="truth", stiffness=k), float(rng.uniform(0.01, 0.04))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--truths", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    base = paper_robot()
    cond = pose_conditioning(base)
    print(f"poses: 8 acceptance poses, condition number of d ln f / d ln K "
          f"{cond['stiffness']:.3g} (with a tool mass {cond['with_tool_mass']:.3g})")
    k_err, z_err, f_err, times, cpu, warn = [], [], [], [], [], 0
    for i in range(args.truths):
        rng = np.random.default_rng(args.seed + i)
        robot, zeta = truth(rng)
        records = acceptance_records(robot, zeta, rng=rng)
        t0, c0 = time.perf_counter(), time.process_time()
        cal = calibrate(records, base)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        warn += bool(cal.warnings)
        for w in cal.warnings:
            print(f"  truth {args.seed + i}: warning: {w}")
        k_err.append(cal.stiffness / robot.stiffness - 1)
        z_err.append(cal.damping_ratio / zeta - 1)
        q = np.array([r.q for r in records])
        f_err.append(np.max(np.abs(modal_analysis(cal.robot, q).frequencies_hz
                                   / modal_analysis(robot, q).frequencies_hz - 1)))
    k_err, z_err, f_err, times = map(np.array, (k_err, z_err, f_err, times))
    n = args.truths
    ok_k = np.all(np.abs(k_err) <= 0.01, axis=1)
    ok_z = np.abs(z_err) <= 0.10
    ok_f = f_err <= 0.005
    pct = (50, 90, 95, 100)

    def row(name, a):
        return f"  {name:<28}" + "".join(f"{100 * np.percentile(np.abs(a), p):>9.3f}" for p in pct)

    print(f"{n} truths (seeds {args.seed}..{args.seed + n - 1}), |error| in % at percentiles "
          + " ".join(f"{p}" for p in pct))
    for j in range(3):
        print(row(f"stiffness K{j + 1}", k_err[:, j]))
    print(row("damping ratio zeta", z_err))
    print(row("max frequency error (poses)", f_err))
    print(f"  stiffness within 1 % (every joint): {ok_k.sum()}/{n} = {100 * ok_k.mean():.0f} %")
    print(f"  zeta within 10 %:                   {ok_z.sum()}/{n} = {100 * ok_z.mean():.0f} %")
    print(f"  all three together:                 {(ok_k & ok_z).sum()}/{n}")
    print(f"  frequencies within 0.5 %:           {ok_f.sum()}/{n}")
    print(f"  truths with a warning:              {warn}/{n}")
    print(f"identification time [s]: wall median {np.median(times):.2f}, max {times.max():.2f}; "
          f"CPU median {np.median(cpu):.2f}, max {max(cpu):.2f} (budget 5 s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
