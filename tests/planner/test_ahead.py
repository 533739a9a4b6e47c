"""planner.ahead: legs planned while the ordering runs are taken only where the final tour has
exactly their request, and a move taken is the move the plan would have planned itself; the
legs planned ahead are the quick tour's, each edge both ways."""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import pytest

from dynamics.robot import paper_robot
from planner import ahead, leg_pool
from planner import plan as planner_plan
from planner.motion import plan_move
from planner.motion.request import MoveRequest
from planner.ordering import order_holes
from planner.pattern import pattern_from_dict
from planner.request import PlanOptions, PlanRequest

ROBOT = paper_robot()


def _grid(rows: int, cols: int) -> dict:
    """A flat vertical panel 0.7 m ahead, 25 mm pitch (bench/plan.py's grid)."""
    return {"holes": [{"id": f"h{r}_{c}", "position": [0.7, (c - (cols - 1) / 2) * 0.025,
                                                        (r - (rows - 1) / 2) * 0.025],
                       "normal": [1.0, 0.0, 0.0]} for r in range(rows) for c in range(cols)]}


def test_leg_key_tells_poses_and_states_apart():
    a = MoveRequest(ROBOT, ROBOT.home, ROBOT.home + 0.1)
    same = MoveRequest(ROBOT, ROBOT.home.copy(), ROBOT.home + 0.1)
    assert ahead.leg_key(a) == ahead.leg_key(same)
    for other in (MoveRequest(ROBOT, ROBOT.home, ROBOT.home + 0.2),
                  MoveRequest(ROBOT, ROBOT.home + 0.1, ROBOT.home),
                  MoveRequest(ROBOT, ROBOT.home, ROBOT.home + 0.1, current_state=np.full(6, 1e-9))):
        assert ahead.leg_key(other) != ahead.leg_key(a)


def test_the_quick_tours_legs_are_planned_both_ways_until_the_full_tour_is_in():
    rng = np.random.default_rng(3)
    cands = [ROBOT.home + rng.uniform(-0.3, 0.3, (1, 3)) for _ in range(12)]
    tour = order_holes(cands, ROBOT.home, ROBOT.limits, time_limit_s=0.05)

    def leg_requests(o):
        path = [ROBOT.home] + [o.q[h] for h in o.order]
        return [MoveRequest(ROBOT, a, b) for a, b in zip(path[:-1], path[1:], strict=True)]

    full: Future = Future()
    sent = []
    with ThreadPoolExecutor(1) as pool:
        def submit(reqs, gen):
            sent.extend(reqs)
            if len(sent) >= 8:  # the full tour comes in after four tasks
                full.set_result(tour)
            return pool.submit(lambda: [plan_move(r, "ruckig") for r in reqs])

        order, planned = ahead.order_planning_ahead(full, lambda: tour, leg_requests, submit,
                                                    time.monotonic() + 60)
    assert order is tour
    forward = leg_requests(tour)
    back = [MoveRequest(ROBOT, r.target_q, r.current_q) for r in forward[1:]]
    assert ahead.leg_key(sent[0]) == ahead.leg_key(forward[0])
    assert ahead.leg_key(sent[1]) == ahead.leg_key(MoveRequest(ROBOT, ROBOT.home,
                                                               tour.q[tour.order[-1]]))
    for k in range(1, 4):  # each edge, then the same edge the other way
        assert ahead.leg_key(sent[2 * k]) == ahead.leg_key(forward[k])
        assert ahead.leg_key(sent[2 * k + 1]) == ahead.leg_key(back[k - 1])
    assert 0 < len(planned) <= len(sent)
    for req in sent:
        if ahead.leg_key(req) in planned:
            move = planned[ahead.leg_key(req)]
            np.testing.assert_array_equal(move.profile.jerk, plan_move(req, "ruckig").profile.jerk)


@pytest.fixture
def spied(monkeypatch):
    """The legs planned ahead in the next plan, and a budget that leaves time for some."""
    seen = {}
    real = ahead.order_planning_ahead

    def spy(*args):
        order, planned = real(*args)
        seen.update(planned)
        return order, planned

    monkeypatch.setattr(ahead, "order_planning_ahead", spy)
    monkeypatch.setattr(planner_plan, "plan_budget_s", lambda n: 1.0)
    # workers with their solvers before the ordering starts: a pool an earlier test started
    # without them spends the ordering's budget building them, and plans nothing ahead
    leg_pool.shutdown_pool()
    leg_pool.start_pool(ROBOT)
    return seen


def test_a_leg_taken_ahead_is_the_move_the_plan_would_have_planned(spied):
    req = PlanRequest.for_robot(ROBOT, pattern_from_dict(_grid(5, 12)),
                                options=PlanOptions(timing="ocp"))
    res = planner_plan.plan(req, ROBOT)
    taken = res.stage_times_s["legs_taken_ahead"]
    assert res.stage_times_s["legs_planned_ahead"] == len(spied) > 0
    moves = [s.move for s in res.trajectory.segments if hasattr(s, "move")]
    hits = [m for m in moves if spied.get(ahead.leg_key(m.request)) is m]
    assert 0 < len(hits) <= taken  # (a leg taken may still be planned again, as any)
    for m in hits:
        again = plan_move(m.request)
        assert again.status == m.status
        for name in ("knots", "q", "qd", "qdd", "jerk"):
            np.testing.assert_array_equal(getattr(again.profile, name), getattr(m.profile, name))
