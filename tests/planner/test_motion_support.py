"""Seeded move sets shared by the motion tests (and a check that they are what they say)."""

from __future__ import annotations

import numpy as np

from dynamics.kinematics import ik_all
from dynamics.robot import paper_robot
from planner.motion.request import MoveRequest

ROBOT = paper_robot()


def workspace_pose(rng: np.random.Generator) -> np.ndarray:
    """A reachable front_up pose in front of the robot (where panels are), shape (3,)."""
    while True:
        p = rng.uniform([0.45, -0.45, -0.45], [0.95, 0.45, 0.45])
        if 0.15 < np.linalg.norm(p) < 0.95:
            return ik_all(ROBOT, p).q[0, 0]


def random_requests(n: int, seed: int) -> list[MoveRequest]:
    """n seeded rest-to-rest moves: mostly hole-to-hole steps (up to 0.05 rad per joint), then
    medium (up to 0.5 rad) and long ones, one-joint moves, zero-length and 1e-9 rad moves."""
    rng = np.random.default_rng(seed)
    lo, hi = ROBOT.joint_min, ROBOT.joint_max
    out = []
    for i in range(n):
        a = workspace_pose(rng)
        kind = i % 20
        if kind < 13:
            b = a + rng.uniform(-0.05, 0.05, 3)
        elif kind < 16:
            b = a + rng.uniform(-0.5, 0.5, 3)
        elif kind == 16:
            b = workspace_pose(rng)
        elif kind == 17:
            b = a.copy()
            b[rng.integers(3)] += rng.uniform(-0.3, 0.3)
        elif kind == 18:
            b = a.copy()
        else:
            b = a + rng.choice([-1.0, 1.0], 3) * 1e-9
        out.append(MoveRequest(ROBOT, a, np.clip(b, lo, hi)))
    return out


def torque_heavy_request() -> MoveRequest:
    """A move whose time-optimal ruckig profile breaks a torque limit (joint 2 swinging the
    stretched-out arm up against gravity; MODEL.md's limits)."""
    return MoveRequest(ROBOT, np.array([0.0, 0.6, -0.2]), np.array([0.6, -0.9, 0.3]))


def test_random_requests_are_seeded_and_reachable():
    a = random_requests(40, 3)
    b = random_requests(40, 3)
    assert all(np.array_equal(x.current_q, y.current_q) for x, y in zip(a, b, strict=True))
    assert all(np.array_equal(x.target_q, y.target_q) for x, y in zip(a, b, strict=True))
    kinds = {float(np.max(np.abs(r.distance))) == 0.0 for r in a}
    assert kinds == {True, False}  # zero-length moves are in the set
    assert any(0 < np.max(np.abs(r.distance)) <= 2e-9 for r in a)


def plan_all(backend, requests):
    """Plan every request; -> list of Move (a backend that cannot plan a move of this set
    raises, which fails the calling test)."""
    return [backend.plan(r) for r in requests]


def assert_valid(moves) -> None:
    """Every move passes the validator again, on another uniform grid (2 ms against the
    backends' 1 ms, plus every breakpoint and velocity extremum), and ends on its target."""
    from planner.validate import validate_move

    for m in moves:
        report = validate_move(m, max_step_s=2e-3)
        assert report.ok, (m.backend, m.status, report.message(), m.request.to_json())
        q_end = m.evaluate(np.array([m.duration]))[0][0]
        assert np.allclose(q_end, m.request.target_q, rtol=0, atol=1e-9)
