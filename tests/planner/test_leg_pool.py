"""planner.leg_pool: the pool starts every worker with its solvers; `leg_moves` plans every leg
in leg order, in process and in the pool, planning again the legs its check asks for and
keeping the legs it is given."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dynamics.robot import paper_robot
from planner import leg_pool
from planner.motion import plan_move
from planner.motion.request import MoveRequest
from planner.settle_chain import replace_state

ROBOT = paper_robot()


def _legs(n: int) -> list:
    poses = ROBOT.home + np.linspace(0.0, 0.3, n + 1)[:, None] * np.array([1.0, -0.5, 0.5])
    return [MoveRequest(ROBOT, a, b, ROBOT.limits) for a, b in zip(poses[:-1], poses[1:],
                                                                    strict=True)]


def _models_in_worker(barrier):
    import os

    from planner.motion import ocp_problem

    barrier.wait(timeout=120)  # one task per worker
    return os.getpid(), len(ocp_problem._MODELS)


def test_start_pool_starts_every_worker_with_its_solvers():
    leg_pool.shutdown_pool()
    try:
        leg_pool.start_pool(ROBOT)
        pool = leg_pool._POOL
        n = pool._max_workers
        assert len(pool._processes) == n
        with pool._mp_context.Manager() as manager:
            barrier = manager.Barrier(n)
            found = [f.result() for f in [pool.submit(_models_in_worker, barrier)
                                          for _ in range(n)]]
        variants = 2 * 3 * 2  # velocity rows or not, three torque modes, two IPOPT option sets
        assert sorted(pid for pid, _ in found) == sorted(pool._processes)
        assert all(count == variants for _, count in found)
    finally:
        leg_pool.shutdown_pool()


@pytest.mark.parametrize("in_pool", [False, True])
def test_a_leg_the_check_asks_for_again_is_planned_again_in_leg_order(in_pool):
    """`leg_moves`'s check sees every leg in order, and the leg it asks for again (once here) is
    replaced by the move of the request it returned, in process and in the pool."""
    n = leg_pool.PARALLEL_MIN_LEGS + 2 if in_pool else 5
    reqs = _legs(n)
    again = replace_state(reqs[2], np.full(6, 1e-4))
    seen = []

    def check(k, move):
        seen.append(k)
        return again if k == 2 and seen.count(2) == 1 else None

    moves = leg_pool.leg_moves(reqs, "ruckig", time.monotonic() + 120, lambda _f: None, check)
    assert seen == [0, 1, 2] + list(range(2, n))
    assert len(moves) == n
    assert np.array_equal(moves[2].request.current_state, again.current_state)
    for k in (0, 1, *range(3, n)):
        assert np.array_equal(moves[k].request.target_q, reqs[k].target_q)
        assert np.array_equal(moves[k].request.current_state, np.zeros(6))


def test_leg_moves_keeps_the_leg_order_around_the_legs_it_is_given():
    n = leg_pool.PARALLEL_MIN_LEGS + 3
    reqs = _legs(n)
    for legs in (reqs, reqs[:5]):  # in the pool and in process
        known = {k: plan_move(legs[k], "ruckig") for k in (0, 3, len(legs) - 1)}
        seen: list = []
        moves = leg_pool.leg_moves(legs, "ruckig", time.monotonic() + 120, lambda _f: None,
                                   lambda k, _m, seen=seen: seen.append(k), known)
        assert seen == list(range(len(legs)))
        assert all(moves[k] is m for k, m in known.items())
        for k, move in enumerate(moves):
            np.testing.assert_array_equal(move.request.target_q, legs[k].target_q)
