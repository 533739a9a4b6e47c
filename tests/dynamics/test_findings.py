"""The paper's findings: the moves, the impact torque and the slice counts behind them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.findings import (
    LARGE_PERCENTILE,
    QUANTITIES,
    few_near_90,
    format_findings,
    gravity_finding,
    impact_torque,
    impact_torque_finding,
    paper_findings,
    rest_to_rest_move,
    slice_counts,
    slice_finding,
    turned_direction,
)
from dynamics.impact import Gun
from dynamics.kinematics import fk
from dynamics.rigid_body import inverse_dynamics
from dynamics.robot import Limits, paper_robot
from dynamics.vibration_map import MapGrid, build_map

ROBOT = paper_robot()


@pytest.fixture(scope="module")
def vmap():
    """10 deg in theta1 (so the slices 80 and 100 deg are grid slices), 30 deg in theta2, 3."""
    return build_map(ROBOT, Gun(), MapGrid((36, 12, 12)), workers=1)


def test_move_is_rest_to_rest_and_holds_every_limit():
    rng = np.random.default_rng(1)
    lim = ROBOT.limits
    for _ in range(4):
        a, b = rng.uniform(ROBOT.joint_min, ROBOT.joint_max, (2, 3))
        t, q, qd, qdd, k = rest_to_rest_move(ROBOT, a, b)
        np.testing.assert_allclose(q[0], a, atol=1e-9)
        np.testing.assert_allclose(q[-1], b, atol=1e-9)
        np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-9)
        assert np.all(np.abs(qd) <= lim.velocity * (1 + 1e-9))
        assert np.all(np.abs(qdd) <= lim.acceleration * (1 + 1e-9))
        tau = inverse_dynamics(ROBOT, q, qd, qdd)
        assert np.all(np.abs(tau) <= lim.torque * (1 + 1e-6))
        assert k >= 1.0 and t[-1] > 0


def test_a_move_at_its_torque_limit_is_slowed_just_enough():
    # a long, fast swing of joint 2 from horizontal: gravity plus inertia pass 300 N m
    a, b = np.deg2rad([0.0, -170.0, 0.0]), np.deg2rad([120.0, 10.0, 0.0])
    t, q, qd, qdd, k = rest_to_rest_move(ROBOT, a, b)
    assert k > 1.0
    ratio = np.abs(inverse_dynamics(ROBOT, q, qd, qdd)) / ROBOT.limits.torque
    assert ratio.max() == pytest.approx(1.0, abs=1e-6)


def test_gravity_finding_at_the_default_limits_and_far_below_them():
    fast = gravity_finding(ROBOT, n_moves=6, seed=2)
    assert fast.rms_gravity[0] == 0.0 and not fast.holds[0]  # joint 1: vertical axis, G1 = 0
    assert np.all(fast.holds[1:])
    # ten times slower (v / 10, a / 100, j / 1000): the inertial part falls a hundredfold
    lim = ROBOT.limits
    slow_limits = Limits(0.1 * lim.velocity, 0.01 * lim.acceleration, 0.001 * lim.jerk, lim.torque)
    slow = gravity_finding(ROBOT.with_limits(slow_limits), n_moves=6, seed=2)
    np.testing.assert_allclose(slow.rms_gravity[1:], fast.rms_gravity[1:], rtol=0.2)
    assert np.all(slow.rms_dynamic < 0.05 * fast.rms_dynamic)
    assert np.all(slow.gravity_share[1:] > 0.95)


def test_impact_torque_is_the_gradient_of_the_push_work():
    rng = np.random.default_rng(3)
    q = rng.uniform(-math.pi, math.pi, (5, 3))
    e = np.array([0.6, 0.48, 0.64])
    h = 1e-6
    grad = np.stack(
        [(fk(ROBOT, q + h * d) @ e - fk(ROBOT, q - h * d) @ e) / (2 * h) for d in np.eye(3)], -1
    )
    np.testing.assert_allclose(impact_torque(ROBOT, q, e, 1300.0), 1300.0 * grad, atol=1e-5)


def test_impact_torque_finding(vmap):
    f = impact_torque_finding(vmap)
    assert np.all(f.holds)  # 1300 N on a 1 m arm against at most 196 N m of gravity
    assert f.median_gravity[0] == 0.0
    assert np.all((0 <= f.impact_share) & (f.impact_share <= 1))
    assert np.all(f.median_spring_ratio < 1)  # 2 ms pulses: the springs see less than J^T e F0


def test_slice_counts_are_the_cells_above_the_map_percentile(vmap):
    counts = slice_counts(vmap)
    for name in QUANTITIES:
        field = vmap.field(name)
        thr = np.percentile(field, LARGE_PERCENTILE)
        want = [int((field[int(a) // 10] > thr).sum()) for a in counts.theta1_deg]
        assert counts.counts[name].tolist() == want
        assert counts.thresholds[name] == pytest.approx(thr)
    assert counts.cells == 144
    assert counts.counts["peak_deflection_j2"][2] == 0  # theta1 = 90: push along the joint axes
    assert counts.counts["peak_deflection_j3"][2] == 0
    assert few_near_90(counts.counts["peak_deflection_j2"], counts.theta1_deg)
    assert not few_near_90(counts.counts["peak_deflection_j1"], counts.theta1_deg)


def test_slice_finding_checks_its_symmetries(vmap):
    f = slice_finding(vmap, sample=60)
    assert f.block_coupling < 1e-12
    assert f.cos_scaling < 1e-9
    assert f.turn_check < 1e-9
    np.testing.assert_allclose(f.along_y.direction, [0.0, 1.0, 0.0], atol=1e-15)
    # a vertical push loads joints 2-3 alike at every theta1 and never joint 1
    z = f.along_z
    np.testing.assert_allclose(z.direction, [0.0, 0.0, 1.0])
    assert np.all(z.counts["peak_deflection_j1"] == 0)
    for name in QUANTITIES[1:]:
        assert len(set(z.counts[name].tolist())) == 1


def test_turned_direction():
    np.testing.assert_allclose(turned_direction([1.0, 0.0, 0.0], 90.0), [0.0, 1.0, 0.0], atol=0)
    np.testing.assert_allclose(turned_direction([0.0, 0.0, 1.0], 37.0), [0.0, 0.0, 1.0])


def test_format_findings_states_all_three(vmap):
    text = format_findings(paper_findings(vmap, n_moves=3))
    for mark in ("Finding (i)", "Finding (ii)", "Finding (iii)", "joint 2", "corners"):
        assert mark in text
