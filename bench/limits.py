"""Limits benchmark: many seeded random moves per backend through the independent validator.

For each backend (ruckig, toppra: 100,000 moves; the OCP: 10,000) a seeded set of moves is
planned and every returned move is validated again by `planner.validate.validate_move`
(velocity, acceleration, jerk, torque from Newton-Euler, joint range, continuity, start and
end). Printed per backend: moves, violations (returned moves with any value beyond 1e-9
relative of its limit -- must be 0), failures (typed errors: `InfeasibleMotionError`,
`LimitViolation`; counted by type), untyped failures (any other exception -- must be 0), the
statuses, the largest value / limit ratio of each kind over all moves, and the wall time.

The moves (robot `paper_robot()`, default limits unless said):
- 30 % random pairs over the whole joint range;
- 15 % short moves (1e-6 to 0.05 rad on every joint);
- 10 % one joint at a time (the others still);
- 5 % zero-length moves;
- 5 % 1e-9 rad moves (one joint or all);
- 15 % moves that ride the limits: long moves over most of the range (velocity limit), moves
  ending or starting on the joint range's edge, moves through the stretched-out, torque-heavy
  poses (q2, q3 near 0 or pi, large joint-2 and joint-3 moves);
- 20 % random pairs with random limits (each limit of each joint scaled by 0.2 to 3).

Every move starts from a random carried state (the ringing a rivet's blow train leaves at its
start pose, with a random gun direction, scaled by a random factor in [0, 1.5]): the OCP cancels
it, so its moves are not the rest-to-rest ones of the first round. Every returned move is also
re-checked on a dense 0.25 ms grid by code independent of the validator (numpy Newton-Euler on
the samples, limits compared directly): "dense violations" must be 0 too, so the validator's 0
can fail.

Usage: ``python bench/limits.py [--moves 100000] [--ocp-moves 10000] [--workers 1]
[--backends ruckig,toppra,ocp] [--seed 7]``. The replayable JSON of the first two failures
of each kind (and of the first two violations) per backend is printed.
"""

from __future__ import annotations

import argparse
import logging
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from dynamics.errors import RivetplanError
from dynamics.impact import Gun
from dynamics.response import impact_end_state
from dynamics.rigid_body import inverse_dynamics
from dynamics.robot import Limits, default_limits, paper_robot
from planner.motion import get_backend
from planner.motion.request import MoveRequest
from planner.validate import validate_move

KINDS = ("velocity", "acceleration", "jerk", "torque")


def random_moves(n: int, seed: int) -> list[tuple]:
    """n seeded moves (category, current_q, target_q, limits as dict or None for default,
    carried state (6,))."""
    rng = np.random.default_rng(seed)
    robot = paper_robot()
    lo, hi = robot.joint_min, robot.joint_max
    cats = ["random", "short", "one_joint", "zero", "tiny", "ride", "random_limits"]
    weights = np.array([0.30, 0.15, 0.10, 0.05, 0.05, 0.15, 0.20])
    picks = rng.choice(len(cats), size=n, p=weights)
    base = default_limits().to_dict()
    out = []
    for c in picks:
        cat = cats[c]
        a = rng.uniform(lo, hi)
        limits = None
        if cat in ("random", "random_limits"):
            b = rng.uniform(lo, hi)
            if cat == "random_limits":
                limits = {k: (np.asarray(v) * rng.uniform(0.2, 3.0, 3)).tolist()
                          for k, v in base.items()}
        elif cat == "short":
            b = a + rng.choice([-1, 1], 3) * 10 ** rng.uniform(-6, np.log10(0.05), 3)
        elif cat == "one_joint":
            b = a.copy()
            j = rng.integers(3)
            b[j] = rng.uniform(lo[j], hi[j])
        elif cat == "zero":
            b = a.copy()
        elif cat == "tiny":
            step = np.zeros(3)
            if rng.random() < 0.5:
                step[rng.integers(3)] = 1e-9
            else:
                step[:] = 1e-9
            b = a + rng.choice([-1, 1], 3) * step
        else:
            a, b = _riding(rng, lo, hi)
        out.append((cat, a, np.clip(b, lo, hi), limits))
    states = carried_states(robot, np.array([m[1] for m in out]).reshape(-1, 3), seed)
    return [m + (x,) for m, x in zip(out, states, strict=True)]


def _riding(rng, lo, hi):
    kind = rng.integers(4)
    if kind == 0:  # long: across most of the range (velocity limit)
        a = lo + rng.uniform(0.0, 0.1, 3) * (hi - lo)
        b = hi - rng.uniform(0.0, 0.1, 3) * (hi - lo)
        return (a, b) if rng.random() < 0.5 else (b, a)
    if kind == 1:  # to or from the edge of the joint range
        a = rng.uniform(lo, hi)
        b = np.where(rng.random(3) < 0.5, lo, hi)
        return (a, b) if rng.random() < 0.5 else (b, a)
    if kind == 2:  # stretched out, torque-heavy: q2, q3 near 0 or pi, big joint-2/3 moves
        a = np.array([rng.uniform(lo[0], hi[0]), rng.choice([0.0, -3.0]) + rng.normal(0, 0.2),
                      rng.normal(0, 0.2)])
        b = np.array([rng.uniform(lo[0], hi[0]), rng.uniform(-1.5, 1.5), rng.normal(0, 0.2)])
        return np.clip(a, lo, hi), np.clip(b, lo, hi)
    a = rng.uniform(lo, hi)  # one joint swings through its whole range
    b = a.copy()
    j = rng.integers(3)
    a[j], b[j] = lo[j], hi[j]
    return a, b


def _request(move, robot):
    _, a, b, limits, state = move
    lim = Limits(**{k: np.asarray(v) for k, v in limits.items()}) if limits else None
    return MoveRequest(robot, a, b, lim, current_state=state)


def carried_states(robot, starts: np.ndarray, seed: int) -> np.ndarray:
    """The ringing of a blow train at each start pose (random unit gun direction), scaled by a
    random factor in [0, 1.5]: (n, 6) [rad, rad/s]."""
    rng = np.random.default_rng(seed + 1)
    e = rng.normal(size=starts.shape)
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    d, dd = impact_end_state(robot, starts, Gun(), e)
    return np.hstack([d, dd]) * rng.uniform(0.0, 1.5, size=(starts.shape[0], 1))


DENSE_STEP_S = 2.5e-4  # [s] four times the validator's grid, no breakpoints, no refinement


def dense_violations(move, limits: Limits, robot) -> int:
    """Samples beyond a limit by more than 1e-9 relative on a uniform 0.25 ms grid (plus the
    end), checked here without the validator: velocity, acceleration, jerk, rigid-body
    torque."""
    t = np.r_[np.arange(0.0, move.duration, DENSE_STEP_S), move.duration]
    q, qd, qdd, jerk = move.evaluate(t)
    tau = inverse_dynamics(robot, q, qd, qdd)
    bad = 0
    for x, lim in ((qd, limits.velocity), (qdd, limits.acceleration), (jerk, limits.jerk),
                   (tau, limits.torque)):
        bad += int(np.any(np.abs(x) > np.asarray(lim) * (1 + 1e-9)))
    return bad


def run_chunk(args) -> dict:
    """Plan and validate a chunk of moves with one backend (runs in a worker process)."""
    backend_name, moves = args
    logging.disable(logging.WARNING)
    robot = paper_robot()
    backend = get_backend(backend_name)
    out = {"n": 0, "violations": 0, "dense_violations": 0, "failures": Counter(), "untyped": 0,
           "status": Counter(), "ratio": {k: 0.0 for k in KINDS}, "examples": []}
    for move in moves:
        out["n"] += 1
        req = _request(move, robot)
        try:
            planned = backend.plan(req)
        except RivetplanError as exc:
            name = type(exc).__name__
            out["failures"][name] += 1
            _example(out, f"failure {name}", move[0], exc.message, req)
            continue
        except Exception as exc:  # noqa: BLE001 -- counted: must be zero
            out["untyped"] += 1
            _example(out, "untyped", move[0], repr(exc), req)
            continue
        out["status"][planned.status.split(" (")[0].split(";")[0]] += 1
        report = validate_move(planned)
        out["dense_violations"] += dense_violations(planned, req.limits, robot) > 0
        for k in KINDS:
            out["ratio"][k] = max(out["ratio"][k], report.peak_ratio.get(k, 0.0))
        if not report.ok:
            out["violations"] += 1
            _example(out, "violation", move[0], report.message(), req)
    return out


def _example(out: dict, kind: str, category: str, message: str, req) -> None:
    """Keep the first two examples of each kind (with their replayable request JSON)."""
    if sum(1 for e in out["examples"] if e[0] == kind) < 2:
        out["examples"].append((kind, category, message[:300], req.to_json()))


def merge(parts: list[dict]) -> dict:
    tot = {"n": 0, "violations": 0, "dense_violations": 0, "failures": Counter(), "untyped": 0,
           "status": Counter(), "ratio": {k: 0.0 for k in KINDS}, "examples": []}
    for p in parts:
        for k in ("n", "violations", "dense_violations", "untyped"):
            tot[k] += p[k]
        tot["failures"].update(p["failures"])
        tot["status"].update(p["status"])
        for k in KINDS:
            tot["ratio"][k] = max(tot["ratio"][k], p["ratio"][k])
        tot["examples"] += p["examples"]
    return tot


def bench(backend: str, n: int, seed: int, workers: int, chunk: int = 500) -> None:
    moves = random_moves(n, seed)
    chunks = [(backend, moves[i : i + chunk]) for i in range(0, n, chunk)]
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            parts = list(pool.map(run_chunk, chunks))
    else:
        parts = [run_chunk(c) for c in chunks]
    tot = merge(parts)
    wall = time.perf_counter() - t0
    cats = Counter(m[0] for m in moves)
    print(f"{backend}: {tot['n']} moves ({', '.join(f'{k} {v}' for k, v in sorted(cats.items()))})")
    print(f"{backend}: violations {tot['violations']} (dense re-check: "
          f"{tot['dense_violations']}), failures {sum(tot['failures'].values())} "
          f"({dict(tot['failures'])}), untyped failures {tot['untyped']}")
    print(f"{backend}: statuses {dict(tot['status'])}")
    print(f"{backend}: largest value / limit: " +
          ", ".join(f"{k} {v:.6f}" for k, v in tot["ratio"].items()))
    print(f"{backend}: wall {wall:.1f} s ({wall / max(n, 1) * 1e3:.2f} ms per move, "
          f"{workers} worker(s))")
    shown: Counter = Counter()
    for kind, cat, msg, req in tot["examples"]:
        shown[kind] += 1
        if shown[kind] <= 2:
            print(f"{backend}: {kind} [{cat}] {msg}\n  replay: {req}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=100_000)
    parser.add_argument("--ocp-moves", type=int, default=10_000)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--backends", default="ruckig,toppra,ocp")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    for name in args.backends.split(","):
        n = args.ocp_moves if name == "ocp" else args.moves
        bench(name, n, args.seed, args.workers)


if __name__ == "__main__":
    main()
