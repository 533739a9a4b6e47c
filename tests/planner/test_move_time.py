"""move_time against ruckig's own synchronised duration, the independent answer."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dynamics.robot import Limits, paper_robot
from planner.errors import InvalidParameterError
from planner.move_time import (
    joint_min_time,
    move_time,
    move_time_matrix,
    ruckig_duration,
)

TORQUE = np.ones(3)


def _limit_sets() -> list[Limits]:
    rng = np.random.default_rng(7)
    out = [
        paper_robot().limits,
        # velocity below a^2 / j: the acceleration limit is never reached
        Limits(np.array([0.5, 0.8, 0.3]), np.full(3, 20.0), np.full(3, 400.0), TORQUE),
    ]
    for _ in range(3):
        out.append(
            Limits(
                rng.uniform(0.2, 6.0, 3),
                rng.uniform(1.0, 60.0, 3),
                rng.uniform(5.0, 3000.0, 3),
                TORQUE,
            )
        )
    return out


LIMIT_SETS = _limit_sets()


def _pairs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Seeded pairs: tiny, zero-length, long, one joint at a time, log-uniform mixtures."""
    q0 = rng.uniform(-3.0, 3.0, (n, 3))
    kind = np.arange(n) % 6
    sign = rng.choice([-1.0, 1.0], (n, 3))
    d = sign * 10.0 ** rng.uniform(-9.0, 0.8, (n, 3))  # 1e-9 .. 6.3 rad
    d[kind == 0] = sign[kind == 0] * 1e-9  # tiny
    d[kind == 1] = 0.0  # zero-length
    d[kind == 2] = rng.uniform(-6.0, 6.0, (np.sum(kind == 2), 3))  # long
    one = kind == 3  # one joint at a time
    d[one] *= np.arange(3)[None, :] == (np.arange(np.sum(one)) % 3)[:, None]
    return q0, q0 + d


@pytest.mark.parametrize("k", range(len(LIMIT_SETS)))
def test_equals_ruckig(k):
    limits = LIMIT_SETS[k]
    q0, q1 = _pairs(np.random.default_rng(100 + k), 480)  # 5 x 480 = 2400 pairs in all
    ours = move_time(q0, q1, limits)
    ref = ruckig_duration(q0, q1, limits)
    assert ours.shape == (480,)
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=0.0)
    assert np.all(ours[1::6] == 0.0)  # the zero-length moves


def test_cases_all_covered():
    """The sampled distances reach all three profile cases for the paper's limits."""
    lim = paper_robot().limits
    v, a, j = lim.velocity, lim.acceleration, lim.jerk
    d_acc = 2 * a**3 / j**2  # a reached from here on
    d_cruise = v * (v / a + a / j)  # v reached from here on (v > a^2 / j for these limits)
    q0, q1 = _pairs(np.random.default_rng(100), 480)
    d = np.abs(q1 - q0)
    assert np.any((d > 0) & (d < d_acc))
    assert np.any((d > d_acc) & (d < d_cruise))
    assert np.any(d > d_cruise)


def test_one_joint_textbook_values():
    lim = paper_robot().limits  # v = 3.403 rad/s, a = 20 rad/s^2, j = 400 rad/s^3, joint 1
    v = lim.velocity[0]
    # neither limit reached: T = 4 (D / 2j)^(1/3)
    assert joint_min_time(0.016, v, 20.0, 400.0) == pytest.approx(4 * (0.016 / 800) ** (1 / 3))
    # acceleration reached (D = 2 a^3 / j^2 = 0.1 rad is the boundary): T = 4 a / j there
    assert joint_min_time(0.1, v, 20.0, 400.0) == pytest.approx(0.2, rel=1e-12)
    # cruise: T = v / a + a / j + D / v
    assert joint_min_time(3.0, v, 20.0, 400.0) == pytest.approx(v / 20 + 0.05 + 3.0 / v)


def test_symmetric_and_broadcast():
    lim = paper_robot().limits
    q0, q1 = _pairs(np.random.default_rng(3), 300)
    np.testing.assert_array_equal(move_time(q0, q1, lim), move_time(q1, q0, lim))
    single = move_time(q0[5], q1[5], lim)
    assert np.shape(single) == () and single == move_time(q0, q1, lim)[5]
    np.testing.assert_array_equal(
        move_time(q0, q1[0], lim), move_time(q0, np.broadcast_to(q1[0], q0.shape), lim)
    )


def test_matrix_equals_pairwise_calls():
    lim = LIMIT_SETS[2]
    c = np.random.default_rng(4).uniform(-3, 3, (60, 3))
    m = move_time_matrix(c, lim)
    assert m.shape == (60, 60)
    np.testing.assert_array_equal(m, m.T)
    np.testing.assert_array_equal(np.diag(m), 0.0)
    i, k = np.meshgrid(np.arange(60), np.arange(60), indexing="ij")
    np.testing.assert_array_equal(m, move_time(c[i], c[k], lim))
    rect = move_time_matrix(c[:7], lim, targets=c[10:])
    np.testing.assert_array_equal(rect, m[:7, 10:])


@pytest.mark.exclusive
def test_matrix_is_fast_for_1000_configs():
    c = np.random.default_rng(5).uniform(-3, 3, (1000, 3))
    lim = paper_robot().limits
    move_time_matrix(c[:10], lim)
    t0 = time.perf_counter()
    move_time_matrix(c, lim)
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize(
    "q_from, q_to, match",
    [
        (np.zeros(2), np.zeros(3), r"q_from must have shape \(\.\.\., 3\), got \(2,\)"),
        (np.zeros(3), [0.0, np.nan, 0.0], r"q_to\[1\] must be finite, got nan"),
    ],
)
def test_invalid_input(q_from, q_to, match):
    with pytest.raises(InvalidParameterError, match=match):
        move_time(q_from, q_to, paper_robot().limits)


def test_invalid_limits_and_matrix_shape():
    with pytest.raises(InvalidParameterError, match="limits must be a dynamics.robot.Limits"):
        move_time(np.zeros(3), np.ones(3), {"velocity": 1.0})
    with pytest.raises(InvalidParameterError, match=r"configs must have shape \(n, 3\)"):
        move_time_matrix(np.zeros((2, 2, 3)), paper_robot().limits)
