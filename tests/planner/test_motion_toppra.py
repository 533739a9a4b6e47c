"""The toppra backend: time-optimal along the straight joint path (checked against the closed
form of a velocity- and acceleration-limited single-joint move), jerk-filtered, torque held."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics.robot import Limits
from planner.motion import MoveRequest, ToppraBackend
from planner.motion.toppra_backend import best_path_acceleration
from tests.planner.test_motion_support import (
    ROBOT,
    assert_valid,
    plan_all,
    random_requests,
    torque_heavy_request,
)


@pytest.mark.parametrize("group", range(4))
def test_1000_random_moves_hold_every_limit_on_the_straight_path(group):
    reqs = random_requests(1000, seed=12)[group * 250 : (group + 1) * 250]
    moves = plan_all(ToppraBackend(), reqs)
    assert_valid(moves)
    for req, m in zip(reqs, moves, strict=True):
        if m.duration == 0:
            continue
        t = np.linspace(0, m.duration, 7)
        q = m.evaluate(t)[0]
        d = req.distance
        s = (q - req.current_q) @ d / (d @ d)  # fraction of the straight path
        assert np.allclose(q, req.current_q + s[:, None] * d, atol=1e-12)
        assert np.all(np.diff(s) >= -1e-12)


def test_toppra_time_is_the_trapezoid_of_a_single_joint_move():
    """Joint 1 only, torque loose: TOPP = 1/v + v/a (velocity reached) in path units; the
    filter adds exactly 2 a / j."""
    lim = Limits(np.array([1.0, 1, 1]), np.array([5.0, 5, 5]), np.array([200.0] * 3),
                 np.array([1e4, 1e4, 1e4]))
    a, dist = np.array([-1.0, -0.7, 1.4]), 2.0
    req = MoveRequest(ROBOT, a, a + [dist, 0, 0], lim)
    move = ToppraBackend(gridpoints=400).plan(req)
    keep = 1 - ToppraBackend().margin
    v, acc = keep * 1.0 / dist, keep * 5.0 / dist  # path units
    acc_used = best_path_acceleration(v, acc, 200.0 / dist)
    assert acc_used == pytest.approx(acc)  # long move: the full acceleration is best
    expected = 1 / v + v / acc
    assert move.info["toppra_time_s"] == pytest.approx(expected, rel=2e-3)
    assert move.info["filter_s"] == pytest.approx(2 * acc / (200.0 / dist), rel=1e-5)
    assert move.duration == pytest.approx(expected + 2 * acc * dist / 200.0, rel=2e-3)


def test_holds_the_torque_limit_that_ruckig_breaks():
    req = torque_heavy_request()
    move = ToppraBackend().plan(req)
    assert_valid([move])
    assert move.info["torque_margin"] >= 0.02


def test_tiny_moves_are_short():
    a = np.array([0.2, -0.6, 1.3])
    for b in (a + [1e-9, 0, 0], a + 1e-9):
        move = ToppraBackend().plan(MoveRequest(ROBOT, a, b))
        assert_valid([move])
        assert move.duration < 2e-3
