"""solve_order against brute force; order_holes' permutation, branch DP and plan bookkeeping."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import planner.ordering as ordering
from dynamics.robot import paper_robot
from planner.errors import InvalidParameterError
from planner.move_time import move_time
from planner.ordering import branch_cost_matrix, order_holes, solve_order

LIMITS = paper_robot().limits
HOME = paper_robot().home


def _brute(c: np.ndarray, start, closed: bool) -> float:
    n = len(c)
    best = np.inf
    for perm in itertools.permutations(range(n)):
        if (start is not None and perm[0] != start) or (closed and start is None and perm[0]):
            continue
        idx = np.array(perm)
        cost = c[idx[:-1], idx[1:]].sum() + (c[idx[-1], idx[0]] if closed and n > 1 else 0.0)
        best = min(best, cost)
    return float(best)


def _path_cost(c, order, closed):
    idx = np.array(order)
    return c[idx[:-1], idx[1:]].sum() + (c[idx[-1], idx[0]] if closed else 0.0)


def _random_cost(rng, n, integer):
    if integer:
        m = rng.integers(0, 50, (n, n))
        return np.triu(m, 1) + np.triu(m, 1).T
    xy = rng.uniform(0.0, 3.0, (n, 2))
    return np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))


@pytest.mark.parametrize("integer", [True, False])
@pytest.mark.parametrize("closed", [False, True])
def test_optimum_equals_brute_force(integer, closed):
    rng = np.random.default_rng(11 + integer + 2 * closed)
    for n in range(1, 9):
        for trial in range(3):
            c = _random_cost(rng, n, integer)
            start = None if trial == 0 else int(rng.integers(n))
            res = solve_order(c, start=start, closed=closed)
            assert sorted(res.order) == list(range(n))
            if start is not None:
                assert res.order[0] == start
            assert res.cost == pytest.approx(_path_cost(c, res.order, closed), abs=1e-12)
            best = _brute(c, start, closed)
            if integer:  # unscaled: exact
                assert res.scale == 1.0 and res.cost == best
            else:  # scaled to 0..65534: each edge within max / 131068
                assert best <= res.cost <= best + n * c.max() / 131068 + 1e-12


def test_tiny_instances():
    assert solve_order([[0.0]]).order == (0,)
    assert solve_order([[0.0]], start=0, closed=True).cost == 0.0
    two = [[0.0, 2.5], [2.5, 0.0]]
    assert solve_order(two, start=1).order == (1, 0)
    assert solve_order(two, start=1).cost == 2.5
    assert solve_order(two, closed=True).cost == 5.0
    three = np.array([[0, 1, 5], [1, 0, 1], [5, 1, 0]])
    assert solve_order(three, start=0).order == (0, 1, 2)
    assert solve_order(three).cost == 2
    assert solve_order(three, start=1).cost == 6  # 1 -> 0 -> 2 or 1 -> 2 -> 0


@pytest.mark.parametrize("n", [25, 40])
def test_line_instances_with_local_search(n):
    """Points on a line: the optima are known; n > 20 runs fast_tsp.find_tour."""
    x = np.random.default_rng(n).permutation(n).astype(float)
    c = np.abs(x[:, None] - x[None, :])
    left, mid = int(np.argmin(x)), int(np.flatnonzero(x == n // 2)[0])
    kw = {"time_limit_s": 0.2}
    assert solve_order(c, start=left, **kw).cost == pytest.approx(n - 1)
    assert solve_order(c, **kw).cost == pytest.approx(n - 1)
    assert solve_order(c, closed=True, **kw).cost == pytest.approx(2 * (n - 1))
    res = solve_order(c, start=mid, restarts=2, **kw)
    assert res.solver == "fast_tsp.find_tour" and res.order[0] == mid
    assert res.wall_time_s < kw["time_limit_s"] + 0.05
    assert res.cost == pytest.approx(n - 1 + min(n // 2, n - 1 - n // 2))


def test_open_path_repair_when_dummy_is_not_beside_start():
    c = np.abs(np.arange(5.0)[:, None] - np.arange(5.0)[None, :])
    path = ordering._open_path(c, [0, 5, 4, 3, 2, 1], start=2)  # dummy 5 between 0 and 4
    assert sorted(path) == list(range(5)) and path[0] == 2
    assert _path_cost(c, path, False) <= _path_cost(c, [0, 4, 3, 2, 1], False) + c.max()


@pytest.mark.parametrize(
    "cost, match",
    [
        (np.zeros((2, 3)), r"cost must be a non-empty square matrix, got shape \(2, 3\)"),
        (np.zeros((0, 0)), r"non-empty square matrix"),
        ([[0, 1, np.nan], [1, 0, 1], [np.nan, 1, 0]], r"cost\[0, 2\] = nan is not finite"),
        ([[0, 1, 2], [1, 0, np.inf], [2, np.inf, 0]], r"cost\[1, 2\] = inf is not finite"),
        ([[0, 1, 2], [1, 0, -3], [2, -3, 0]], r"cost\[1, 2\] = -3\.0 is negative"),
        ([[0, 1, 2], [1, 0, 4], [2, 5, 0]], r"cost\[1, 2\] = 4\.0 differs from cost\[2, 1\]"),
        ([["a", "b"], ["c", "d"]], r"cost must be a numeric matrix"),
    ],
)
def test_invalid_matrix_names_the_entry(cost, match):
    with pytest.raises(InvalidParameterError, match=match) as info:
        solve_order(cost)
    assert info.value.details and info.value.details[0]["field"] == "cost"


def test_invalid_start_and_budget():
    c = np.ones((3, 3)) - np.eye(3)
    with pytest.raises(InvalidParameterError, match=r"start must be a node index in \[0, 3\)"):
        solve_order(c, start=3)
    with pytest.raises(InvalidParameterError, match="time_limit_s must be finite and > 0"):
        solve_order(c, time_limit_s=0.0)
    with pytest.raises(InvalidParameterError, match="restarts must be an integer >= 1, got 0"):
        solve_order(c, restarts=0)


# -- order_holes ---------------------------------------------------------------------------


def _holes(rng, n, k_max=3):
    return [HOME + rng.uniform(-1.5, 1.5, (int(rng.integers(1, k_max + 1)), 3)) for _ in range(n)]


@pytest.mark.parametrize("closed", [False, True])
def test_order_is_a_permutation_and_legs_add_up(closed):
    cands = _holes(np.random.default_rng(21), 30)
    plan = order_holes(cands, HOME, LIMITS, closed=closed, time_limit_s=0.2)
    assert sorted(plan.order) == list(range(30))
    assert plan.leg_times.shape == (31 if closed else 30,)
    for h, b in enumerate(plan.branch):
        np.testing.assert_array_equal(plan.q[h], cands[h][b])
    path = np.vstack([HOME, plan.q_visits] + ([HOME] if closed else []))
    np.testing.assert_allclose(plan.leg_times, move_time(path[:-1], path[1:], LIMITS))
    assert plan.total_time == pytest.approx(plan.leg_times.sum())
    as_given = order_holes(cands, HOME, LIMITS, closed=closed, as_given=True)
    assert plan.total_time < as_given.total_time


def test_as_given_keeps_the_request_order():
    cands = _holes(np.random.default_rng(22), 12)
    plan = order_holes(cands, HOME, LIMITS, as_given=True)
    assert plan.order == tuple(range(12)) and plan.solver == "as_given"
    assert plan.solver_wall_time_s == 0.0


def test_one_and_two_holes():
    one = order_holes([np.array([[0.3, -0.5, 1.0], [0.1, -0.7, 1.2]])], HOME, LIMITS)
    assert one.order == (0,) and one.leg_times.shape == (1,)
    assert one.total_time == pytest.approx(float(move_time(HOME, one.q[0], LIMITS)))
    one_closed = order_holes([HOME + 0.2], HOME, LIMITS, closed=True)
    np.testing.assert_allclose(one_closed.leg_times, [move_time(HOME, HOME + 0.2, LIMITS)] * 2)
    near, far = HOME + [0.1, 0, 0], HOME + [1.0, 0, 0]
    two = order_holes([far[None], near[None]], HOME, LIMITS)
    assert two.order == (1, 0)  # the nearer hole first on an open path
    assert order_holes([], HOME, LIMITS).order == ()


def test_closed_vs_open():
    cands = _holes(np.random.default_rng(23), 7, k_max=2)
    open_ = order_holes(cands, HOME, LIMITS)
    closed = order_holes(cands, HOME, LIMITS, closed=True)
    assert closed.leg_times.shape == (8,) and open_.leg_times.shape == (7,)
    assert closed.leg_times[-1] == pytest.approx(move_time(closed.q_visits[-1], HOME, LIMITS))
    assert closed.total_time >= open_.total_time - 1e-12


def test_branch_dp_picks_the_cheaper_branch():
    """Greedy per leg would take branch 0 of hole A (nearer the start); the DP sees hole B."""
    start = np.zeros(3)
    hole_a = np.array([[0.30, 0, 0], [-0.35, 0, 0]])  # branch 0: nearer start, far from B
    hole_b = np.array([[-1.0, 0, 0]])
    plan = order_holes([hole_a, hole_b], start, LIMITS, as_given=True)
    assert plan.branch == (1, 0)
    t = lambda x: float(move_time(np.zeros(3), [x, 0, 0], LIMITS))  # noqa: E731
    assert plan.total_time == pytest.approx(t(0.35) + t(0.65))
    tie = order_holes([np.array([[0.5, 0, 0], [-0.5, 0, 0]])], start, LIMITS)
    assert tie.branch == (0,)  # an exact tie goes to the lower-vibration branch


def test_branch_dp_is_exact_for_the_sequence():
    rng = np.random.default_rng(24)
    cands = _holes(rng, 5, k_max=3)
    for closed in (False, True):
        plan = order_holes(cands, HOME, LIMITS, closed=closed, as_given=True)
        best = np.inf
        for pick in itertools.product(*(range(len(c)) for c in cands)):
            q = np.array([c[b] for c, b in zip(cands, pick, strict=True)])
            path = np.vstack([HOME, q] + ([HOME] if closed else []))
            best = min(best, float(move_time(path[:-1], path[1:], LIMITS).sum()))
        assert plan.total_time == pytest.approx(best, rel=1e-12)


def test_branch_cost_matrix_is_the_least_over_branch_pairs(monkeypatch):
    cands = _holes(np.random.default_rng(25), 9)
    monkeypatch.setattr(ordering, "_CHUNK_ELEMENTS", 40)  # several blocks
    m = branch_cost_matrix(cands, HOME, LIMITS)
    nodes = cands + [HOME[None]]
    assert m.shape == (10, 10)
    np.testing.assert_array_equal(m, m.T)
    for i, j in itertools.combinations(range(10), 2):
        ref = move_time(nodes[i][:, None, :], nodes[j][None, :, :], LIMITS).min()
        assert m[i, j] == ref


def test_invalid_candidates():
    with pytest.raises(InvalidParameterError, match=r"candidates\[1\] must have shape \(k, 3\)"):
        order_holes([HOME[None], np.zeros((2, 2))], HOME, LIMITS)
    with pytest.raises(InvalidParameterError, match=r"candidates\[0\] must be finite"):
        order_holes([np.full((1, 3), np.nan)], HOME, LIMITS)
    with pytest.raises(InvalidParameterError, match=r"start_q must be a finite array"):
        order_holes([HOME[None]], HOME[:2], LIMITS)
