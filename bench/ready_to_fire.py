"""Ready-to-fire benchmark: how soon after leaving a hole may the gun fire at the next one?

One fixed, seeded set of 200 hole-to-hole moves at the default limits (MODEL.md), every one
timed by five methods:

- ``ocp``: the vibration-aware OCP (planner.motion, the default backend);
- ``toppra``: time-optimal along the straight joint path (velocity, acceleration, torque), with
  its jerk filter;
- peer (a) ``ruckig_wait``: ruckig at the full limits, then wait until the residual tip
  amplitude has decayed below the tolerance;
- peer (b) input shapers on ruckig, each at a standard tuning: ``zvd`` (ZVD on mode 1),
  ``zvd_mean`` (ZVD at the mean of modes 1 and 2, which sit close together), ``zvd_two`` (ZVD
  on mode 1 and on mode 2 in series), ``ei`` and ``ei_mean`` (the extra-insensitive shaper);
- peer (c) ``ruckig_jerk``: ruckig with its jerk limit lowered per move just far enough that the
  residual is within the tolerance on arrival.

Per method: medians of the move time, the residual tip amplitude at arrival, the ready-to-fire
time (move + settle to 0.05 mm, `Move.settle_time`) and the solve time (wall clock in Python of
the backend's `plan`, validation included), then the OCP's ratios against each peer from the
same run, on lines that start with ``ocp``. Per-class medians follow (neighbour steps, panel
jumps, random pairs), so that no class hides behind the overall median.

The moves, seeded (`hole_moves`):
- the holes of the example patterns (examples/flat_panel.json, examples/curved_panel.json, in
  the robot base frame through their panel frames), every hole reached on the "front_up" IK
  branch (elbow up, the branch of the home pose); if the examples cannot be read, a generated
  flat panel instead (x = 0.75 m, y and z in [-0.3, 0.3] m, 25 mm pitch), and the header says so;
- 120 neighbour steps: a random hole to another hole of the same pattern 20 to 51 mm away (one
  or two rivet pitches, or a diagonal) -- what most moves of a riveting tour are;
- 50 panel jumps: two holes of the same pattern 0.1 to 0.5 m apart (a new row, a new stringer);
- 30 random reachable pairs: two random points of the reachable space in front of the robot
  (x in [0.45, 0.95] m, |y| <= 0.5 m, |z| <= 0.5 m, inside the reach), front_up branch.

A further class, ``ringing`` (``--ringing 60``): neighbour steps that start in the ringing the
default gun's 20 blows leave at the hole they leave (the moves of a real plan). Then every
method's emitted moves are scored again, the motion fixed, under models whose natural
frequencies are off by +-1, 2, 5 and 10 % (every stiffness scaled by (1 + e)^2) and whose
damping ratio is 0.01 or 0.04 (the ringing then also from that model): the median
ready-to-fire per model and class, and the OCP against the best robust peer at each.

Usage: ``python bench/ready_to_fire.py [--moves 200] [--seed 20240613] [--repeat 1]
[--ringing 60] [--no-robustness]``
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dynamics.errors import RivetplanError
from dynamics.impact import Gun
from dynamics.kinematics import ik_all
from dynamics.propagation import motion_vibration
from dynamics.response import impact_end_state, target_modes
from dynamics.robot import RobotModel, paper_robot
from planner.band import Band
from planner.motion import OcpBackend, ToppraBackend, plan_move
from planner.motion.move import arrival_from_state
from planner.motion.request import MoveRequest
from planner.motion.ruckig_backend import RuckigBackend
from planner.motion.shaping import JerkTunedRuckigBackend, ZvdBackend
from planner.pattern import read_pattern

PITCH_M = 0.025
PANEL_X_M = 0.75
PANEL_HALF_M = 0.3
BRANCH = 0  # "front_up"
CLASSES = (("neighbour", 0.60), ("jump", 0.25), ("random", 0.15))
TOLERANCE_M = 5e-5
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
EXAMPLE_FILES = ("flat_panel.json", "curved_panel.json")


def generated_panel() -> np.ndarray:
    """Hole positions of a generated flat panel, (625, 3), [m] (25 x 25 on a 25 mm pitch)."""
    ticks = np.arange(-PANEL_HALF_M, PANEL_HALF_M + 1e-9, PITCH_M)
    y, z = np.meshgrid(ticks, ticks, indexing="ij")
    return np.stack([np.full(y.size, PANEL_X_M), y.ravel(), z.ravel()], axis=1)


def example_panels() -> tuple[list[np.ndarray], str]:
    """Hole positions (n, 3) [m] in the base frame per example pattern, and their source."""
    try:
        pats = [read_pattern(EXAMPLES / name) for name in EXAMPLE_FILES]
    except (OSError, RivetplanError) as exc:
        return [generated_panel()], f"generated panel (examples unreadable: {exc})"
    return [np.asarray(p.positions_base()) for p in pats], "examples " + ", ".join(EXAMPLE_FILES)


def _ik(robot: RobotModel, points: np.ndarray) -> np.ndarray:
    sol = ik_all(robot, points)
    q = sol.q[:, BRANCH]
    inside = np.all((q >= robot.joint_min) & (q <= robot.joint_max), axis=1)
    return np.where((sol.reachable[:, BRANCH] & inside)[:, None], q, np.nan)


def _pair(rng, holes, q_holes, lo, hi):
    """Two reachable holes of one pattern lo to hi [m] apart."""
    while True:
        i, j = rng.integers(len(holes), size=2)
        d = np.linalg.norm(holes[i] - holes[j])
        if lo <= d <= hi and np.isfinite(q_holes[i]).all() and np.isfinite(q_holes[j]).all():
            return q_holes[i], q_holes[j]


def hole_moves(robot: RobotModel, n_moves: int = 200, seed: int = 20240613):
    """The benchmark's moves: (list of (class, current_q (3,), target_q (3,)) [rad], source)."""
    rng = np.random.default_rng(seed)
    panels, source = example_panels()
    q_panels = [_ik(robot, holes) for holes in panels]
    counts = [int(round(f * n_moves)) for _, f in CLASSES]
    counts[0] += n_moves - sum(counts)
    moves = []
    for cls, n, lo, hi in (("neighbour", counts[0], 0.020, 0.051), ("jump", counts[1], 0.1, 0.5)):
        for k in range(n):
            p = k % len(panels)
            moves.append((cls, *_pair(rng, panels[p], q_panels[p], lo, hi)))
    inner, outer = robot.reach
    while len(moves) < n_moves:
        pts = rng.uniform([0.45, -0.5, -0.5], [0.95, 0.5, 0.5], size=(2, 3))
        r = np.linalg.norm(pts, axis=1)
        q = _ik(robot, pts)
        if np.all((r > inner + 0.05) & (r < outer - 0.05)) and np.isfinite(q).all():
            moves.append(("random", q[0], q[1]))
    return moves, source


METHODS = (
    ("ocp", lambda: OcpBackend()),
    ("ocp_robust", lambda: OcpBackend()),  # its requests carry ROBUST_BAND
    ("toppra", lambda: ToppraBackend()),
    ("ruckig_wait", lambda: RuckigBackend()),
    ("zvd", lambda: ZvdBackend()),
    ("zvd_mean", lambda: ZvdBackend(kind="zvd_mean")),
    ("zvd_two", lambda: ZvdBackend(kind="zvd_two")),
    ("ei", lambda: ZvdBackend(kind="ei")),
    ("ei_mean", lambda: ZvdBackend(kind="ei_mean")),
    ("ruckig_jerk", lambda: JerkTunedRuckigBackend()),
)
PEERS = (("a", "ruckig_wait"), ("b1", "zvd"), ("b2", "zvd_mean"), ("b3", "zvd_two"),
         ("b4", "ei"), ("b5", "ei_mean"), ("c", "ruckig_jerk"))
# the robust OCP's band: every stiffness within +-10.25 %, i.e. natural frequencies within the
# +-5 % the moves are scored under (its models: `Band.ocp_models`), zeta 0.015-0.03
ROBUST_BAND = Band(stiffness_rel=1.05**2 - 1)
ROBUST_PEERS = ("zvd", "zvd_mean", "zvd_two", "ei", "ei_mean", "ruckig_jerk")
# model errors the emitted moves are scored under (the motion fixed): natural frequency
# error (every stiffness scaled by (1 + e)^2) and damping ratio
ERRORS = ((0.0, None), (0.01, None), (-0.01, None), (0.02, None), (-0.02, None),
          (0.05, None), (-0.05, None), (0.10, None), (-0.10, None), (0.0, 0.01), (0.0, 0.04))


def ringing_state(robot: RobotModel, q) -> np.ndarray:
    """The ringing the default gun's 20 blows leave at pose q (3,): (d, d') (6,)."""
    d, dd = impact_end_state(robot, np.asarray(q)[None], Gun(), Gun().push_direction())
    return np.r_[d[0], dd[0]]


def ready_under(robot: RobotModel, move, freq_err: float, zeta, ringing: bool) -> float:
    """Ready-to-fire time [s] of the emitted move under a model with its natural frequencies
    off by freq_err (relative) and damping ratio zeta (None: the nominal): the ringing it
    starts in and its arrival both from that model."""
    zeta = move.request.options.zeta if zeta is None else zeta
    stiff = robot.stiffness * (1.0 + freq_err) ** 2
    true = replace(robot, stiffness=stiff)
    x0 = ringing_state(true, move.request.current_q) if ringing else np.zeros(6)
    vib = motion_vibration(true, zeta, move.profile, x0)
    tm = target_modes(true, move.request.target_q)
    res = arrival_from_state(tm, zeta, vib.final, vib.transition)
    return move.duration + res.settle_time(TOLERANCE_M)


def run(n_moves: int, seed: int, repeat: int = 1, ringing: int = 0):
    robot = paper_robot()
    moves, source = hole_moves(robot, n_moves, seed)
    if ringing:  # neighbour steps from the ringing of the blows at the hole they leave
        extra, _ = hole_moves(robot, int(round(ringing / CLASSES[0][1])), seed + 1)
        moves += [("ringing", q0, q1) for cls, q0, q1 in extra if cls == "neighbour"]
    backends = {name: make() for name, make in METHODS}
    # build caches outside the timing (every OCP solver variant, toppra's import)
    backends["ocp"].prepare(robot)
    warm = MoveRequest(robot, moves[0][1], moves[0][2])
    for b in backends.values():
        plan_move(warm, b)
    requests = [MoveRequest(robot, q0, q1,
                            current_state=ringing_state(robot, q0) if cls == "ringing" else None)
                for cls, q0, q1 in moves]
    _, band_k = ROBUST_BAND.ocp_models(robot)
    robust = [replace(r, band=ROBUST_BAND, band_states=np.array(
        [ringing_state(replace(robot, stiffness=k), r.current_q) for k in band_k])
        if m[0] == "ringing" else None) for r, m in zip(requests, moves, strict=True)]
    rows = {name: [] for name in backends}
    for name, backend in backends.items():  # one method at a time over every move
        for req in (robust if name == "ocp_robust" else requests):
            walls = []
            for _ in range(repeat):  # the backends are deterministic: same move each time
                t0 = time.perf_counter()
                move = plan_move(req, backend)
                walls.append(time.perf_counter() - t0)
            wall = min(walls)
            rows[name].append((move.duration, move.residual.tip_amplitude,
                               move.ready_time(TOLERANCE_M), wall, move.status, move))
    return moves, source, {k: np.array([r[:4] for r in v]) for k, v in rows.items()}, rows


def robustness(moves, rows) -> None:
    """Median ready-to-fire per method when the model the moves meet is not the one they were
    planned in (the motion fixed), per class of move."""
    robot = paper_robot()
    classes = np.array([m[0] for m in moves])
    for cls in ("all", "holes", *sorted(set(classes))):
        # "holes": the moves from rest (every class but ringing), the acceptance's 200
        sel = (np.ones(len(moves), bool) if cls == "all" else classes != "ringing"
               if cls == "holes" else classes == cls)
        print(f"robustness ({cls}, {sel.sum()} moves): median ready-to-fire [s] per model")
        head = "  ".join(f"{_err_name(e, z):>9}" for e, z in ERRORS)
        print(f"  {'method':<12} {head}")
        table = {}
        for name, rs in rows.items():
            if name == "toppra":
                continue
            vals = [np.median([ready_under(robot, r[5], e, z, m[0] == "ringing")
                               for r, m, k in zip(rs, moves, sel, strict=True) if k])
                    for e, z in ERRORS]
            table[name] = vals
            print(f"  {name:<12} " + "  ".join(f"{v:9.3f}" for v in vals))
        for j, (e, z) in enumerate(ERRORS):
            best = min(ROBUST_PEERS, key=lambda n, j=j: table[n][j])
            print(f"  ocp / best robust peer ({best}) at {_err_name(e, z)}: "
                  f"{table['ocp'][j] / table[best][j]:.3f}; ocp_robust / it: "
                  f"{table['ocp_robust'][j] / table[best][j]:.3f}")


def _err_name(e: float, z) -> str:
    return f"zeta {z:g}" if z is not None else ("nominal" if e == 0 else f"f {e:+.0%}")


def _statuses(rows) -> dict:
    out: dict = {}
    for r in rows:
        key = r[4].split(" (")[0].split(";")[0]
        out[key] = out.get(key, 0) + 1
    return out


def report(moves, source, stats, rows, repeat: int = 1) -> None:
    print(f"{len(moves)} moves ({source}) at the default limits; settle tolerance "
          f"{TOLERANCE_M * 1e3:.2f} mm; medians; solve time = wall clock of one plan_move"
          + (f", best of {repeat} runs" if repeat > 1 else ""))
    print(f"{'method':<12} {'move [s]':>9} {'residual [mm]':>14} {'ready [s]':>10} "
          f"{'solve [ms]':>11}")
    med = {k: np.median(v, axis=0) for k, v in stats.items()}
    for name, m in med.items():
        print(f"{name:<12} {m[0]:9.4f} {m[1] * 1e3:14.4f} {m[2]:10.4f} {m[3] * 1e3:11.2f}")
    o = med["ocp"]
    better = min(med[n][2] for n in ROBUST_PEERS)
    for tag, peer in PEERS:
        p = med[peer]
        print(f"ocp vs ({tag}) {peer}: ready-to-fire {o[2] / p[2]:.3f}, move time "
              f"{o[0] / p[0]:.3f}, residual {o[1] / p[1]:.3g}, solve time {o[3] / p[3]:.3g}")
    print(f"ocp vs the best of the shapers and (c): ready-to-fire {o[2] / better:.3f}")
    print(f"ocp median solve time: {o[3] * 1e3:.2f} ms per move (wall, Python); "
          f"90th percentile {np.percentile(stats['ocp'][:, 3], 90) * 1e3:.2f} ms, "
          f"max {stats['ocp'][:, 3].max() * 1e3:.2f} ms")
    statuses = _statuses(rows["ocp"])
    print("ocp statuses: " + ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())))
    rob = stats["ocp_robust"][:, 3]
    print(f"ocp_robust median solve time: {np.median(rob) * 1e3:.2f} ms, 90th percentile "
          f"{np.percentile(rob, 90) * 1e3:.2f} ms; statuses: " + ", ".join(
              f"{k} {v}" for k, v in sorted(_statuses(rows["ocp_robust"]).items())))
    classes = np.array([m[0] for m in moves])
    for cls, _ in CLASSES:
        sel = classes == cls
        parts = [f"{name} {np.median(v[sel, 2]):.3f}" for name, v in stats.items()]
        print(f"class {cls} ({sel.sum()} moves), median ready [s]: " + ", ".join(parts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=200)
    parser.add_argument("--seed", type=int, default=20240613)
    parser.add_argument("--repeat", type=int, default=1,
                        help="plan every move this many times, report the fastest wall time "
                             "(filters out other processes on a shared machine)")
    parser.add_argument("--ringing", type=int, default=60,
                        help="extra neighbour steps that start in a blow train's ringing")
    parser.add_argument("--no-robustness", action="store_true",
                        help="skip the scoring under frequency and damping errors")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    moves, source, stats, rows = run(args.moves, args.seed, args.repeat, args.ringing)
    report(moves, source, stats, rows, repeat=args.repeat)
    if not args.no_robustness:
        robustness(moves, rows)


if __name__ == "__main__":
    main()
