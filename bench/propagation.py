"""Piecewise-frozen propagation against scipy's integration of the model of record.

For a 25 mm hop and an elbow flip (q2 by 2 rad, q3 by 3.2 rad), from a ringing departure
state: the arrival state by `dynamics.propagation.motion_vibration` at several piece sizes
(largest joint turn per frozen piece), against `dynamics.reference.rk_motion_vibration`
(DOP853 at rtol 1e-10, M, C and the modes recomputed at q(t) on every step). Printed: the
pieces, the error of the arrival's tip envelope (absolute and relative to the arrival's own),
and the time. "one piece per knot" is the modes frozen per knot interval; "target" freezes
them at the target pose for the whole move (the first round's model).

Usage: python bench/propagation.py
"""

from __future__ import annotations

import time

import numpy as np

from dynamics.propagation import (
    DQ_PIECE_RAD,
    free_transition,
    motion_vibration,
    pose_modes,
    tip_envelope,
)
from dynamics.reference import rk_motion_vibration
from dynamics.response import motion_response, target_modes
from dynamics.robot import paper_robot
from planner.motion.ruckig_backend import ruckig_profile

CASES = {
    "25 mm hop": ([0.3, -0.6, 1.4], [0.35, -0.58, 1.38]),
    "elbow flip": ([0.3, -1.0, 1.6], [0.5, 1.0, -1.6]),
}
X0 = np.r_[1e-5, -2e-5, 3e-5, 0.0, 1e-3, -1e-3]  # a ringing departure state [rad, rad/s]
ZETA = 0.02


def main() -> None:
    robot = paper_robot()
    lim = robot.limits
    for name, (qa, qb) in CASES.items():
        qa, qb = np.array(qa), np.array(qb)
        prof = ruckig_profile(qa, qb, lim.velocity, lim.acceleration, lim.jerk)
        t0 = time.perf_counter()
        ref = rk_motion_vibration(robot, ZETA, prof, X0)
        t_ref = time.perf_counter() - t0
        modes = pose_modes(robot, qb)
        size = float(tip_envelope(modes, ZETA, ref)[0])
        print(f"{name}: {prof.duration:.3f} s, arrival envelope {size * 1e3:.4f} mm "
              f"(scipy {t_ref:.1f} s)")
        print(f"  {'piece':>18} {'pieces':>7} {'error [um]':>11} {'relative':>9} {'ms':>7}")
        for dq in (100.0, 0.2, 0.05, 0.02, DQ_PIECE_RAD, 0.005):
            t0 = time.perf_counter()
            vib = motion_vibration(robot, ZETA, prof, X0, dq_piece=dq)
            ms = (time.perf_counter() - t0) * 1e3
            err = float(tip_envelope(modes, ZETA, vib.final - ref)[0])
            label = "one piece per knot" if dq == 100.0 else f"{dq:g} rad" + (
                " (default)" if dq == DQ_PIECE_RAD else "")
            print(f"  {label:>18} {vib.t.size - 1:7d} {err * 1e6:11.3f} {err / size:9.2e} "
                  f"{ms:7.2f}")
        # the first round's model: the modes of the target for the whole move
        tm = target_modes(robot, qb)
        frozen = motion_response(tm, ZETA, prof.knots, prof.qdd)
        free = free_transition(modes, ZETA, [prof.duration])[0] @ X0
        state = np.r_[tm.shapes @ frozen.eta, tm.shapes @ frozen.eta_dot] + free
        err = float(tip_envelope(modes, ZETA, state - ref)[0])
        print(f"  {'target (round 1)':>18} {1:7d} {err * 1e6:11.3f} {err / size:9.2e}")


if __name__ == "__main__":
    main()
