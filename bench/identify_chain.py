"""The chain end to end, as far as it exists: identify a truth from simulated records, plan the
flat example with the calibrated robot (and its zeta), and replay the plan on the truth's model:
the residual tip amplitude at every firing, against the 0.05 mm tolerance. Beside it: the plan
made with the paper's (uncalibrated) parameters replayed on the same truth, and the nominal plan
made with the truth's own parameters (the best any identification could do).

The plan's `robust` option (the identified band as its default) is not in this branch; when it
is, plan with it here too. The replay uses the model of record as main has it
(dynamics.propagation, piecewise-frozen modes along each move; MODEL.md).

    nice python bench/identify_chain.py [--truths 3] [--seed 100] [--timing ocp]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dynamics.identify import calibrate
from dynamics.identify_poses import acceptance_records
from dynamics.propagation import free_transition, motion_vibration, pose_modes, tip_envelope
from dynamics.response import impact_end_state
from dynamics.robot import paper_robot
from dynamics.vibration_map import default_map
from planner.band import Band
from planner.pattern import pattern_from_dict
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest
from planner.trajectory import DwellSegment, MoveSegment

FLAT = Path(__file__).resolve().parent.parent / "examples" / "flat_panel.json"
TOLERANCE_M = 5e-5


def plan_flat(robot, zeta: float, timing: str, robust=None):
    d = json.loads(FLAT.read_text())
    d["gun"] = {**d.get("gun", {}), "damping_ratio": zeta}
    pattern = pattern_from_dict(d, 5000)
    opts = PlanOptions(timing=timing, time_limit_s=900.0, robust=robust)
    req = PlanRequest.for_robot(robot, pattern, options=opts)
    return plan(req, robot, default_map())


def replay(result, truth, zeta: float) -> np.ndarray:
    """Residual tip amplitude [m] of the truth at every firing of `result`'s plan, shape (h,):
    the model of record (dynamics.propagation: modes follow q(t) along each move) carried from
    segment to segment, free decay at the hole until the planned first blow, then the dwell's
    free decay plus the blow train's ringing (the recoil -e F), all with the truth's robot and
    zeta, and the plan's own timing."""
    x = np.zeros(6)
    fired = []
    for seg in result.trajectory.segments:
        if isinstance(seg, MoveSegment):
            x = motion_vibration(truth, zeta, seg.move.profile, x0=x).final
        elif isinstance(seg, DwellSegment):
            modes = pose_modes(truth, np.asarray(seg.q)[None])
            at_fire = free_transition(modes, zeta, [seg.settle_s])[0] @ x
            fired.append(float(tip_envelope(modes, zeta, at_fire[None])[0]))
            gun = replace(seg.gun, damping_ratio=zeta)
            end_d, end_v = impact_end_state(truth, np.asarray(seg.q)[None], gun, seg.e[None])
            x = free_transition(modes, zeta, [seg.duration])[0] @ x + np.r_[end_d[0], end_v[0]]
    return np.array(fired)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--truths", type=int, default=3)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--timing", default="ocp")
    args = ap.parse_args(argv)
    base = paper_robot()
    print(f"flat example, timing {args.timing}, tolerance {TOLERANCE_M * 1e3:g} mm; firings within "
          "tolerance on the truth's model, and the plan's cycle")
    for i in range(args.truths):
        rng = np.random.default_rng(args.seed + i)
        truth = replace(base, name="truth", stiffness=base.stiffness * rng.uniform(0.75, 1.25, 3))
        zeta = float(rng.uniform(0.01, 0.04))
        t0 = time.perf_counter()
        cal = calibrate(acceptance_records(truth, zeta, rng=rng), base)
        t_id = time.perf_counter() - t0
        print(f"truth {i}: K/K_paper = {np.round(truth.stiffness / base.stiffness, 3).tolist()}, "
              f"zeta {zeta:.4f}; identified in {t_id:.1f} s: K error "
              f"{np.round(100 * (cal.stiffness / truth.stiffness - 1), 3).tolist()} %, zeta "
              f"error {100 * (cal.damping_ratio / zeta - 1):.2f} %, band "
              f"{np.round(cal.band.stiffness_rel * 100, 3).tolist()} %")
        band = Band.from_identification(cal.band.to_dict())
        rows = (("paper parameters (not identified)", base, 0.02, None),
                ("calibrated robot file", cal.robot, cal.damping_ratio, None),
                ("calibrated, zeta at its 95 % low end", cal.robot, cal.band.damping_ratio[0],
                 None),
                ("calibrated + robust (its intervals)", cal.robot, cal.damping_ratio, band),
                ("truth's own parameters (nominal)", truth, zeta, None))
        for label, robot, z, robust in rows:
            t0 = time.perf_counter()
            res = plan_flat(robot, z, args.timing, robust)
            amp = replay(res, truth, zeta)
            own = replay(res, robot, z)  # the planner's own view (sanity: all within)
            ok = np.mean(amp <= TOLERANCE_M * (1 + 1e-6))
            ok5 = np.mean(amp <= TOLERANCE_M * 1.05)
            print(f"  {label:<36} {100 * ok:6.1f} % of {amp.size} firings within (within "
                  f"1.05x: {100 * ok5:5.1f} %); worst {amp.max() * 1e3:.4f} mm (planner's own "
                  f"view {own.max() * 1e3:.4f} mm); "
                  f"cycle {res.summary.cycle_time_s:.1f} s; planned in "
                  f"{time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
