"""Piecewise-frozen propagation against scipy's integration of the model of record.

For a 25 mm hop and an elbow flip (q2 by 2 rad, q3 by 3.2 rad), from a ringing departure
state: the arrival state by `dynamics.propagation.motion_vibration` at several piece sizes
(largest joint turn per frozen piece), against `dynamics.reference.rk_motion_vibration`
(DOP853 at rtol 1e-10, M, C and the modes recomputed at q(t) on every step). Printed: the
pieces, the error of the arrival's tip envelope (absolute and relative to the arrival's own),
and the time. "one piece per knot" is the modes frozen per knot interval; "target" freezes
them at the target pose for the whole move (the first round's model). A piece is bounded by
a joint turn and by a duration (`DQ_PIECE_RAD`, `MAX_PIECE_S`).

Then OCP moves (16 intervals, no fine LP) that cancel a blow train's ringing: the arrival is
a small remainder of large terms, so a model error shows larger against it. Printed per piece
rule: the largest error of the tip envelope at the move's first blow, as a fraction of the
0.05 mm tolerance, over seeded 20-60 mm hops.

Usage: python bench/propagation.py [--ocp-moves 8]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from dynamics.propagation import (
    DQ_PIECE_RAD,
    MAX_PIECE_S,
    free_transition,
    modal_amplitudes,
    motion_vibration,
    pose_modes,
    tip_envelope,
)
from dynamics.reference import rk_motion_vibration
from dynamics.response import motion_response, target_modes
from dynamics.robot import paper_robot
from planner.motion import OcpBackend, plan_move
from planner.motion.ruckig_backend import ruckig_profile
from planner.motion.samples import ringing_hops

CASES = {
    "25 mm hop": ([0.3, -0.6, 1.4], [0.35, -0.58, 1.38]),
    "elbow flip": ([0.3, -1.0, 1.6], [0.5, 1.0, -1.6]),
}
X0 = np.r_[1e-5, -2e-5, 3e-5, 0.0, 1e-3, -1e-3]  # a ringing departure state [rad, rad/s]
ZETA = 0.02
TOL = 5e-5  # [m] the firing tolerance
# (label, largest joint turn [rad], longest piece [s]) of a piece
RULES = [
    ("one piece per knot", 100.0, math.inf),
    ("0.05 rad", 0.05, math.inf),
    ("0.01 rad", DQ_PIECE_RAD, math.inf),
    ("0.01 rad, 10 ms", DQ_PIECE_RAD, 0.01),
    (f"0.01 rad, {MAX_PIECE_S * 1e3:g} ms (default)", DQ_PIECE_RAD, MAX_PIECE_S),
    ("0.005 rad, 2.5 ms", 0.005, 0.0025),
]


def ocp_moves(robot, n: int) -> None:
    backend = OcpBackend(fire_lp=False)
    worst = {label: 0.0 for label, _, _ in RULES}
    for req in ringing_hops(robot, n, seed=11):
        move = plan_move(req, backend)
        tm = pose_modes(robot, req.target_q)
        wait = move.settle_time(TOL)
        decay = np.exp(-req.options.zeta * tm.omega[0] * wait)  # each mode's decay over the wait
        ref = rk_motion_vibration(robot, req.options.zeta, move.profile, req.current_state)
        for label, dq, dt in RULES:
            vib = motion_vibration(robot, req.options.zeta, move.profile, req.current_state,
                                   dq_piece=dq, max_piece_s=dt)
            amp = np.abs(modal_amplitudes(tm, req.options.zeta, vib.final - ref))[0]
            err = float(np.sum(tm.mode_tip[0] * amp * decay))  # bounds the envelope's error
            worst[label] = max(worst[label], err / TOL)
    print(f"\nOCP moves from a blow train's ringing ({n}): worst error at the first blow")
    for label, _, _ in RULES:
        print(f"  {label:>28} {worst[label] * 100:8.3f} % of the tolerance")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ocp-moves", type=int, default=8)
    args = ap.parse_args()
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
        print(f"  {'piece':>28} {'pieces':>7} {'error [um]':>11} {'relative':>9} {'ms':>7}")
        for label, dq, dt in RULES:
            t0 = time.perf_counter()
            vib = motion_vibration(robot, ZETA, prof, X0, dq_piece=dq, max_piece_s=dt)
            ms = (time.perf_counter() - t0) * 1e3
            err = float(tip_envelope(modes, ZETA, vib.final - ref)[0])
            print(f"  {label:>28} {vib.t.size - 1:7d} {err * 1e6:11.3f} {err / size:9.2e} "
                  f"{ms:7.2f}")
        # the first round's model: the modes of the target for the whole move
        tm = target_modes(robot, qb)
        frozen = motion_response(tm, ZETA, prof.knots, prof.qdd)
        free = free_transition(modes, ZETA, [prof.duration])[0] @ X0
        state = np.r_[tm.shapes @ frozen.eta, tm.shapes @ frozen.eta_dot] + free
        err = float(tip_envelope(modes, ZETA, state - ref)[0])
        print(f"  {'target (round 1)':>28} {1:7d} {err * 1e6:11.3f} {err / size:9.2e}")
    ocp_moves(robot, args.ocp_moves)


if __name__ == "__main__":
    main()
