"""The paper's method, kept as the reference: integrate Eq. 15 numerically with RK45.

scipy's solve_ivp(method="RK45") is MATLAB's ode45. It costs about a second a pose, so it only
checks the exact response (tests, bench), never builds maps.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from dynamics.impact import Gun
from dynamics.kinematics import jacobian
from dynamics.modal import generalized_modes, modal_analysis
from dynamics.rigid_body import mass_matrix
from dynamics.robot import RobotModel


def damping_matrix(mass: np.ndarray, shapes: np.ndarray, omega: np.ndarray, zeta):
    """Modal damping C = M Phi diag(2 zeta w) Phi^T M, shape (..., 3, 3), [N m s/rad], for
    mass (3, 3) or (..., 3, 3), shapes (..., 3, 3), omega (..., 3) and zeta scalar or (...)."""
    scaled = shapes * (2 * np.asarray(zeta, dtype=float)[..., None] * omega)[..., None, :]
    return mass @ scaled @ np.swapaxes(shapes, -1, -2) @ mass


def rk45_impact_response(
    robot: RobotModel,
    q,
    gun: Gun | None = None,
    direction=None,
    rtol: float = 1e-9,
    atol: float = 1e-12,
    fine_dt: float = 1e-5,
):
    """Peak |delta_j| (3,) [rad] and peak tip deflection [m] at one pose q (3,), by RK45.

    Integrates each pulse and each gap between pulses separately (no step across the force's
    kinks), max step w/10, then takes the peak of the dense output on a fine grid refined by
    a bounded scalar search.
    """
    gun = gun or Gun()
    q = np.asarray(q, dtype=float).reshape(1, 3)
    e = gun.push_direction() if direction is None else np.asarray(direction, dtype=float)
    m = mass_matrix(robot, q)[0]
    jac = jacobian(robot, q)[0]
    modes = modal_analysis(robot, q)
    c = damping_matrix(m, modes.shapes[0], modes.omega[0], gun.damping_ratio)
    k = np.diag(robot.stiffness)
    minv = np.linalg.inv(m)
    load = jac.T @ e

    def rhs(t, y):
        f = gun.force(t)
        return np.concatenate([y[3:], minv @ (load * f - c @ y[3:] - k @ y[:3])])

    edges = sorted(
        {0.0, gun.duration_s}
        | {n * gun.period_s for n in range(gun.blows)}
        | {n * gun.period_s + gun.pulse_width_s for n in range(gun.blows)}
    )
    y0 = np.zeros(6)
    pieces = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sol = solve_ivp(
            rhs,
            (a, b),
            y0,
            method="RK45",
            rtol=rtol,
            atol=atol,
            max_step=gun.pulse_width_s / 10,
            dense_output=True,
        )
        pieces.append((a, b, sol.sol))
        y0 = sol.y[:, -1]

    def joint_and_tip(t):
        for a, b, s in pieces:
            if a <= t <= b:
                d = s(t)[:3]
                return np.concatenate([np.abs(d), [np.linalg.norm(jac @ d)]])
        raise ValueError(t)

    peaks = np.zeros(4)
    for a, b, s in pieces:
        tt = np.linspace(a, b, max(3, int(np.ceil((b - a) / fine_dt)) + 1))
        d = s(tt)[:3]
        vals = np.vstack([np.abs(d), np.linalg.norm(jac @ d, axis=0)])
        for i in range(4):
            j = int(np.argmax(vals[i]))
            best = vals[i, j]
            lo, hi = tt[max(j - 1, 0)], tt[min(j + 1, tt.size - 1)]
            if hi > lo:
                r = minimize_scalar(
                    lambda x, i=i: -joint_and_tip(x)[i],
                    bounds=(lo, hi),
                    method="bounded",
                    options={"xatol": 1e-12},
                )
                best = max(best, -r.fun)
            peaks[i] = max(peaks[i], best)
    return peaks[:3], peaks[3]


def rk_motion_vibration(robot: RobotModel, zeta, profile, x0=None, stiffness=None,
                        rtol: float = 1e-10, atol: float = 1e-14) -> np.ndarray:
    """(d, d') at the end of `profile` under the model of record, integrated by scipy:

        d'' = -qdd(t) - M(q(t))^-1 (C(q(t)) d' + K d),  C = M Phi diag(2 zeta w) Phi^T M

    with M, C and the modes recomputed at q(t) at every step (no freezing at all), knot
    interval by knot interval (qdd has kinks there). The independent answer that
    `dynamics.propagation` must converge to.

    zeta : float, or ndarray, shape (K,) -- damping ratio of each model
    stiffness : ndarray, shape (3,) or (K, 3), [N m/rad] -- default the robot's
    x0 : ndarray, shape (6,) or (K, 6), [rad, rad/s] -- departure states, default at rest
    -> ndarray, shape (6,), or (K, 6) when any input is per model. K models on one path are
    one system of 6 K equations (M(q(t)) once a step for all; every model's error is held to
    the tolerances).
    """
    per_model = np.ndim(zeta) > 0 or np.ndim(stiffness) > 1 or np.ndim(x0) > 1
    k = np.atleast_2d(robot.stiffness if stiffness is None else np.asarray(stiffness, float))
    zetas = np.atleast_1d(np.asarray(zeta, dtype=float))
    x = np.atleast_2d(np.zeros(6) if x0 is None else np.asarray(x0, dtype=float))
    count = max(len(k), len(zetas), len(x))
    k = np.broadcast_to(k, (count, 3))
    zetas = np.broadcast_to(zetas, (count,))
    x = np.broadcast_to(x, (count, 6)).copy()
    kmat = k[:, :, None] * np.eye(3)  # (K, 3, 3), diagonal
    knots = np.asarray(profile.knots, dtype=float)

    def rhs(t, y):
        y = y.reshape(count, 6)
        q, _, qdd, _ = profile.evaluate(np.array([t]))
        mass = mass_matrix(robot, q)[0]
        modes = generalized_modes(np.broadcast_to(mass, (count, 3, 3)), kmat)
        c = damping_matrix(mass, modes.shapes, modes.omega, zetas)  # (K, 3, 3)
        force = np.einsum("kab,kb->ka", c, y[:, 3:]) + k * y[:, :3]
        acc = -qdd[0] - np.linalg.solve(mass, force.T).T
        return np.concatenate([y[:, 3:], acc], axis=1).ravel()

    for a, b in zip(knots[:-1], knots[1:], strict=True):
        if b <= a:
            continue
        sol = solve_ivp(rhs, (a, b), x.ravel(), method="DOP853", rtol=rtol, atol=atol)
        x = sol.y[:, -1].reshape(count, 6)
    return x if per_model else x[0]
