import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dynamics.errors import InvalidParameterError
from dynamics.impact import Gun
from dynamics.reference import rk45_impact_response
from dynamics.response import (
    impact_deflection,
    impact_response,
    motion_modal_history,
    motion_response,
    target_modes,
)
from dynamics.robot import paper_robot

ROBOT = paper_robot()


@pytest.mark.parametrize("zeta", [0.02, 0.0])
def test_exact_peaks_match_rk45(zeta):
    rng = np.random.default_rng(100 + int(zeta * 100))
    q = rng.uniform(-np.pi, np.pi, (3, 3))
    e = rng.normal(size=3)
    e /= np.linalg.norm(e)
    gun = Gun(damping_ratio=zeta, direction=e)
    exact = impact_response(ROBOT, q, gun)
    for i in range(3):
        peak_j, peak_tip = rk45_impact_response(ROBOT, q[i], gun)
        np.testing.assert_allclose(exact.peak_deflection[i], peak_j, rtol=1e-6)
        np.testing.assert_allclose(exact.peak_tip_deflection[i], peak_tip, rtol=1e-6)


def test_peak_is_the_max_of_the_exact_history_and_batching_is_consistent():
    gun = Gun()
    q = np.array([[0.3, -0.5, 1.2], [1.0, 0.2, 0.4]])
    both = impact_response(ROBOT, q, gun)
    one = impact_response(ROBOT, q[1], gun)
    np.testing.assert_allclose(one.peak_tip_deflection[0], both.peak_tip_deflection[1], rtol=1e-12)
    t = np.linspace(0, gun.duration_s, 200_001)
    delta, _, tip = impact_deflection(ROBOT, q[1], t, gun)
    sampled = np.abs(delta).max(axis=0)
    assert (both.peak_deflection[1] >= sampled * (1 - 1e-12)).all()
    np.testing.assert_allclose(both.peak_deflection[1], sampled, rtol=1e-5)
    np.testing.assert_allclose(
        both.peak_tip_deflection[1], np.linalg.norm(tip, axis=1).max(), rtol=1e-5
    )


def test_sign_of_push_direction_does_not_change_peaks():
    q = np.array([0.2, -0.7, 1.4])
    a = impact_response(ROBOT, q, Gun(direction=[0.0, 0.6, 0.8]))
    b = impact_response(ROBOT, q, Gun(direction=[0.0, -0.6, -0.8]))
    np.testing.assert_allclose(a.peak_deflection, b.peak_deflection, rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"force_n": -1.0}, r"gun\.force_n must be a finite number > 0, got -1\.0"),
        ({"frequency_hz": 0.0}, r"gun\.frequency_hz must be a finite number > 0, got 0\.0"),
        ({"blows": 0}, r"gun\.blows must be an integer in \[1, 10000\], got 0"),
        ({"blows": 2.5}, r"gun\.blows must be an integer >= 1, got 2\.5"),
        ({"pulse_width_s": 0.05}, r"gun\.pulse_width_s must be shorter than one blow period"),
        ({"damping_ratio": 1.0}, r"gun\.damping_ratio must be in \[0, 1\), got 1\.0"),
        ({"damping_ratio": -0.1}, r"gun\.damping_ratio must be in \[0, 1\), got -0\.1"),
        ({"direction": [0.0, 0.0, 0.0]}, r"gun\.direction must be a unit vector, got \[0\.0, 0\.0"),
        ({"direction": [2.0, 0.0, 0.0]}, r"gun\.direction must be a unit vector.*norm 2"),
    ],
)
def test_invalid_gun_values_name_the_value(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        Gun(**kwargs)


def _reference_motion(tm, zeta, t, qdd):
    """RK45 on the modal equations with qdd interpolated linearly between samples."""
    u = -(qdd @ tm.participation.T)

    def rhs(s, y):
        f = np.array([np.interp(s, t, u[:, i]) for i in range(3)])
        x, v = y[:3], y[3:]
        return np.r_[v, f - 2 * zeta * tm.omega * v - tm.omega**2 * x]

    sol = solve_ivp(
        rhs, (t[0], t[-1]), np.zeros(6), rtol=1e-10, atol=1e-13, max_step=(t[1] - t[0]) / 4
    )
    return sol.y[:3, -1], sol.y[3:, -1]


def test_motion_response_is_exact_for_piecewise_linear_acceleration():
    tm = target_modes(ROBOT, np.array([0.1, -0.6, 1.3]))
    t = np.linspace(0.0, 0.3, 61)
    qdd = np.stack([20 * np.sin(2 * np.pi * t / 0.3 * k) for k in (1, 2, 3)], axis=1)
    res = motion_response(tm, 0.02, t, qdd)
    eta, eta_dot = _reference_motion(tm, 0.02, t, qdd)
    np.testing.assert_allclose(res.eta, eta, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(res.eta_dot, eta_dot, rtol=1e-6, atol=1e-10)
    hist, hist_dot = motion_modal_history(tm, 0.02, t, qdd)
    np.testing.assert_allclose(hist[-1], res.eta, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(hist_dot[-1], res.eta_dot, rtol=1e-9, atol=1e-13)
    tn = np.sort(np.r_[t, 0.1234, 0.2011])  # non-uniform grid, same piecewise-linear signal
    qn = np.stack([np.interp(tn, t, qdd[:, i]) for i in range(3)], axis=1)
    hn, _ = motion_modal_history(tm, 0.02, tn, qn)
    np.testing.assert_allclose(hn[-1], res.eta, rtol=1e-9, atol=1e-15)


def test_settle_time_is_where_the_envelope_crosses_the_tolerance():
    tm = target_modes(ROBOT, np.array([0.0, -0.7, 1.4]))
    t = np.linspace(0.0, 0.2, 41)
    qdd = np.where(t < 0.1, 20.0, -20.0)[:, None] * np.ones(3)
    res = motion_response(tm, 0.02, t, qdd)
    tol = res.tip_amplitude / 16
    ts = res.settle_time(tol)
    assert res.envelope(ts) <= tol * (1 + 1e-9)
    assert res.envelope(ts * (1 - 1e-6)) > tol
    # later excursions of the free vibration never exceed the envelope
    tau = np.linspace(0, 2.0, 4001)
    wd = tm.omega * np.sqrt(1 - 0.02**2)
    s = 0.02 * tm.omega
    x = np.exp(-s * tau[:, None]) * (
        res.eta * np.cos(wd * tau[:, None])
        + (res.eta_dot + s * res.eta) / wd * np.sin(wd * tau[:, None])
    )
    tip = np.linalg.norm(x @ (tm.jacobian @ tm.shapes).T, axis=1)
    assert (tip <= res.envelope(tau) * (1 + 1e-12)).all()
    assert res.settle_time(res.tip_amplitude * 2) == 0.0
