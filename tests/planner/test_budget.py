"""planner.budget (work estimates before work), the typed numerical failures of plan_move,
the streamed sampling of a plan, and the cancellation of a plan's legs in the worker pool."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from dynamics import peaks
from dynamics.blow_train import BlowTrain
from dynamics.errors import TooLargeError
from dynamics.impact import Gun
from dynamics.modal import modal_analysis
from dynamics.robot import Limits, paper_robot
from planner import budget, workers
from planner.errors import InfeasibleMotionError, PlanTimeoutError
from planner.motion import MoveRequest, plan_move
from planner.pattern import pattern_from_dict
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest

ROBOT = paper_robot()
RNG = np.random.default_rng(14)


def _grid(n: int):
    xs, ys = np.linspace(0.45, 0.75, 12), np.linspace(-0.25, 0.25, 12)
    pts = [(x, y) for x in xs for y in ys][:n]
    return pattern_from_dict({"holes": [{"id": f"g{i}", "position": [x, y, 0.3]}
                                        for i, (x, y) in enumerate(pts)]}, 5000)


def test_min_move_time_is_a_lower_bound_of_ruckigs_own_durations():
    lim = ROBOT.limits
    for _ in range(40):
        a = RNG.uniform(-1.0, 1.0, 3)
        b = a + RNG.uniform(-1.5, 1.5, 3)
        scale = 10 ** RNG.uniform(-1, 0, 4)
        limits = Limits(lim.velocity * scale[0], lim.acceleration * scale[1],
                        lim.jerk * scale[2], lim.torque * 10)
        try:
            move = plan_move(MoveRequest(ROBOT, a, b, limits), backend="ruckig")
        except InfeasibleMotionError:
            continue
        bound = budget.min_move_time((b - a)[None], limits)[0]
        assert bound <= move.duration * (1 + 1e-9), (a, b, scale)
        assert bound > 0.2 * move.duration  # and not a useless one


@pytest.mark.exclusive
def test_tiny_limits_are_refused_before_any_move_is_timed():
    lim = ROBOT.limits
    for name, value in (("velocity", 1e-6), ("acceleration", 1e-9), ("jerk", 1e-6)):
        limits = Limits(**{**lim.to_dict(), name: [value] * 3})
        req = PlanRequest.for_robot(ROBOT, _grid(2), limits,
                                    options=PlanOptions(timing="ruckig"))
        t0 = time.perf_counter()
        with pytest.raises(TooLargeError, match="RIVETPLAN_MAX_MOVE_SAMPLES") as info:
            plan(req, ROBOT)
        assert time.perf_counter() - t0 < 2.0
        d = info.value.details[0]
        assert d["estimate"] == "move_samples" and d["value"] > d["limit"]


def test_the_plan_duration_and_the_blow_trains_are_bounded():
    small = budget.Budget(max_plan_duration_s=100.0)
    gun = Gun(frequency_hz=2.0, blows=100)  # 50 s per hole
    with pytest.raises(TooLargeError, match="RIVETPLAN_MAX_PLAN_DURATION_S"):
        budget.check_pattern(3, gun, ROBOT, small)
    with pytest.raises(TooLargeError, match="RIVETPLAN_MAX_SAMPLES_PER_RIVET"):
        budget.check_pattern(1, Gun(frequency_hz=0.5, blows=10_000), ROBOT, budget.Budget())
    with pytest.raises(TooLargeError, match="RIVETPLAN_MAX_BLOW_SAMPLES"):
        budget.check_pattern(5000, Gun(frequency_hz=5.0, blows=1000), ROBOT, budget.Budget())
    budget.check_pattern(5000, Gun(), ROBOT, budget.Budget())  # a real cell's plan passes
    with pytest.raises(TooLargeError, match="RIVETPLAN_MAX_DOWNLOAD_SAMPLES"):
        budget.check_download(20_000.0, 1000.0, budget.Budget())
    budget.check_download(5000 * 1.6, 250.0, budget.Budget())  # 5000 holes at 250 Hz


def test_the_top_frequency_estimate_covers_the_workspace():
    q = RNG.uniform(ROBOT.joint_min, ROBOT.joint_max, (20_000, 3))
    assert modal_analysis(ROBOT, q).frequencies_hz.max() <= budget.top_frequency_hz(ROBOT)


def test_a_blow_train_grid_over_the_hard_cap_is_refused_before_allocating():
    gun = Gun(frequency_hz=0.5, blows=10_000)
    train = BlowTrain(np.array([[100.0, 500.0, 1400.0]]), 0.02, gun)
    with pytest.raises(TooLargeError, match="samples per pose"):
        train.sampled(10_000)


def test_train_peaks_in_blocks_equals_in_one(monkeypatch):
    q = RNG.uniform(-2, 2, (40, 3))
    from dynamics.response import impact_response

    whole = impact_response(ROBOT, q)
    monkeypatch.setattr(peaks, "BLOCK_SAMPLES", 5000)  # blocks of 2 poses
    blocked = impact_response(ROBOT, q)
    # the same peaks to rounding (each block scales its float32 grid by its own largest load)
    np.testing.assert_allclose(whole.peak_deflection, blocked.peak_deflection, rtol=1e-12)
    np.testing.assert_allclose(whole.peak_tip_deflection, blocked.peak_tip_deflection,
                               rtol=1e-12)


def test_numerical_failures_of_a_backend_are_typed():
    huge = Limits(*([1e300] * 3 for _ in range(4)))
    req = MoveRequest(ROBOT, np.zeros(3), np.array([0.3, -0.2, 0.1]), huge)
    with pytest.raises(InfeasibleMotionError, match="ruckig") as info:
        plan_move(req, backend="ruckig")
    assert info.value.details[0]["limits"]["velocity"] == [1e300] * 3


def test_streamed_pieces_are_exactly_the_sampled_trajectory():
    pattern = pattern_from_dict({"holes": [{"id": f"g{i}", "position": p} for i, p in
                                           enumerate([[0.5, 0, 0.3], [0.6, 0.1, 0.3],
                                                      [0.55, -0.1, 0.3]])],
                                 "gun": {"blows": 12}}, 10)
    res = plan(PlanRequest.for_robot(ROBOT, pattern, options=PlanOptions(timing="ruckig")),
               ROBOT)
    whole = res.trajectory.sample(200.0)
    for rows in (5, 37, 1000):
        parts = list(res.trajectory.iter_sample(200.0, max_rows=rows))
        assert len(parts) > 1 or rows == 1000
        for name in ("t", "phase", "hole"):
            got = np.concatenate([getattr(p, name) for p in parts])
            np.testing.assert_array_equal(got, getattr(whole, name), err_msg=name)
        for name in whole.CHANNELS:  # the same to rounding (batched evaluation of the modes)
            got = np.concatenate([getattr(p, name) for p in parts])
            np.testing.assert_allclose(got, getattr(whole, name), rtol=1e-12, atol=1e-18,
                                       err_msg=name)


def test_cancelled_generations():
    assert not workers.cancelled(10**12)
    assert workers.die_with_parent() in (True, False)


@pytest.mark.exclusive
def test_a_timed_out_plan_frees_the_worker_pool_within_1_s():
    from planner import leg_pool

    leg_pool.start_pool(ROBOT)
    try:
        req = PlanRequest.for_robot(ROBOT, _grid(120), options=PlanOptions(
            timing="ocp", time_limit_s=0.4, ordering="as_given"))
        t0 = time.perf_counter()
        with pytest.raises(PlanTimeoutError):
            plan(req, ROBOT)
        stopped = time.perf_counter() - t0
        assert stopped < 0.4 + 1.0
        pool = leg_pool.pool()
        n = pool._max_workers or 1
        t1 = time.perf_counter()
        for f in [pool.submit(math.sqrt, 4.0) for _ in range(4 * n)]:
            assert f.result(timeout=5) == 2.0
        assert time.perf_counter() - t1 < 1.0  # nothing of the old plan runs on
    finally:
        leg_pool.shutdown_pool()
