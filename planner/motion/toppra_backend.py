"""toppra: time-optimal along the straight joint-space path under velocity, acceleration and
torque limits, made jerk-limited by a moving-average (FIR) filter.

The path is q(s) = current + (s / S) (target - current), s in [0, S] (S is chosen so that
toppra's squared path velocity is of order one, which its solver tolerances assume). toppra
(TOPP-RA, seidel solver) gives the path velocity at the gridpoints under the joint velocity and
acceleration limits and the torque limit M(q) qdd + H(q, qd) + G(q) (coefficients from the
numpy rigid-body dynamics, vectorised over the gridpoints). Between gridpoints the path
acceleration is constant, so the fraction sigma(t) = s / S is piecewise quadratic.

toppra knows no jerk: its acceleration jumps. The output is therefore filtered,
sigma_f(t) = (1/w) int_{t-w}^{t} sigma, which keeps the path (a straight line), the start and
the end, keeps every velocity and acceleration bound (an average of values within a bound),
and bounds the jerk by (max sigma'' - min sigma'') / w; w is chosen so that this is the jerk
limit. sigma_f is piecewise cubic with breakpoints at the gridpoint times and those plus w, so
the move is exact piecewise-constant jerk. The filter adds w to the move; toppra therefore
runs with the acceleration (in path units) that minimises toppra's time plus w for a double
integrator on the path, never above the limit. Torque is not an average's friend: the filtered
move is validated, and if it breaks a torque limit the backend reruns toppra with a larger
torque margin (TORQUE_MARGINS); if none holds (a low jerk limit makes the filter wide and moves
the torque peaks), the first attempt is slowed down in time just enough (t -> k t scales
M qdd + H by 1 / k^2; status "time_scaled_for_torque"). toppra is imported here only (it
imports matplotlib at import time).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from dynamics.rigid_body import coriolis, gravity, mass_matrix
from planner.motion.base import begin, finish, infeasible
from planner.motion.move import Move, Profile, merge_knots, profile_from_function
from planner.motion.request import MoveRequest
from planner.motion.ruckig_backend import scale_for_torque
from planner.validate import limit_violation, validate_trajectory

logger = logging.getLogger(__name__)

TORQUE_MARGINS = (0.02, 0.05, 0.1)


def _toppra():
    import toppra  # noqa: PLC0415 -- lazy: toppra imports matplotlib (~1 s)

    logging.getLogger("toppra").setLevel(logging.ERROR)
    return toppra


def _classes():
    """The toppra path and torque-constraint classes (defined once toppra is imported)."""
    if _CLASSES:
        return _CLASSES
    tp = _toppra()
    from toppra.constraint import DiscretizationType, LinearConstraint  # noqa: PLC0415
    from toppra.interpolator import AbstractGeometricPath  # noqa: PLC0415

    class StraightPath(AbstractGeometricPath):
        """q(s) = q0 + s d, s in [0, S]."""

        def __init__(self, q0, d, length):
            super().__init__()
            self.q0, self.d, self.length = np.asarray(q0, float), np.asarray(d, float), length

        def __call__(self, ss, order=0):
            ss = np.asarray(ss, dtype=float)
            shape = ss.shape + (3,)
            if order == 0:
                return self.q0 + ss[..., None] * self.d
            if order == 1:
                return np.broadcast_to(self.d, shape).copy()
            return np.zeros(shape)

        @property
        def dof(self):
            return 3

        @property
        def path_interval(self):
            return np.array([0.0, self.length])

    class StraightTorque(LinearConstraint):
        """|M(q) q' s'' + H(q, q') s'^2 + G(q)| <= tau_max on the straight path (q'' = 0)."""

        def __init__(self, robot, tau_max):
            super().__init__()
            self.robot, self.tau_max = robot, np.asarray(tau_max, float)
            self.dof = 3
            self.identical = True
            self.set_discretization_type(DiscretizationType.Collocation)

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            q = path(gridpoints)
            d = path(gridpoints, 1)
            a = np.einsum("nij,nj->ni", mass_matrix(self.robot, q), d)
            b = coriolis(self.robot, q, d)
            c = gravity(self.robot, q)
            f = np.vstack([np.eye(3), -np.eye(3)])
            g = np.concatenate([self.tau_max, self.tau_max])
            return a, b, c, f, g, None, None

    _CLASSES.update(tp=tp, path=StraightPath, torque=StraightTorque)
    return _CLASSES


_CLASSES: dict = {}


def best_path_acceleration(v: float, a: float, j: float) -> float:
    """Path acceleration a' <= a minimising T(a') + 2 a' / j for a unit rest-to-rest path (v,
    a, j in path units): T = 1/v + v/a' when v^2 / a' <= 1, else 2 / sqrt(a')."""
    cand = a * np.geomspace(1e-6, 1.0, 400)
    t = np.where(v * v / cand <= 1.0, 1.0 / v + v / cand, 2.0 / np.sqrt(cand))
    return float(cand[np.argmin(t + 2.0 * cand / j)])


@dataclass(frozen=True)
class _Sigma:
    """The unfiltered fraction sigma(t): knots t (m+1,), sigma, sigma' at knots, sigma'' per
    segment (m,); and its integral S1 at the knots (m+1,)."""

    t: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    s1: np.ndarray

    def integral(self, t):
        """(S1, sigma, sigma', sigma'') at times t, extended: 0 before, sigma = 1 after."""
        t = np.asarray(t, dtype=float)
        end = self.t[-1]
        tc = np.clip(t, 0.0, end)
        k = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.sdd.size - 1)
        tau = tc - self.t[k]
        u = self.sdd[k]
        s1 = self.s1[k] + tau * (self.s[k] + tau * (self.sd[k] / 2 + tau * u / 6))
        s = self.s[k] + tau * (self.sd[k] + tau * u / 2)
        sd = self.sd[k] + tau * u
        after = t > end
        s1 = np.where(after, self.s1[-1] + (t - end), np.where(t < 0, 0.0, s1))
        s = np.where(after, 1.0, np.where(t < 0, 0.0, s))
        sd = np.where((t < 0) | after, 0.0, sd)
        u = np.where((t < 0) | (t >= end), 0.0, u)
        return s1, s, sd, u


def _sigma_from_toppra(sd_grid: np.ndarray, length: float) -> _Sigma:
    """Piecewise-quadratic sigma(t) from toppra's path velocities at uniform gridpoints."""
    n = sd_grid.size - 1
    ds = length / n
    x = sd_grid**2
    with np.errstate(divide="ignore"):
        dt = 2.0 * ds / (sd_grid[:-1] + sd_grid[1:])
    u = (x[1:] - x[:-1]) / (2.0 * ds)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    s = np.arange(n + 1) * ds / length
    sd = sd_grid / length
    sdd = u / length
    seg = dt * (s[:-1] + dt * (sd[:-1] / 2 + dt * sdd / 6))
    s1 = np.concatenate([[0.0], np.cumsum(seg)])
    return _Sigma(t, s, sd, sdd, s1)


@dataclass(frozen=True)
class ToppraBackend:
    """toppra on the straight joint path + the jerk filter (module docstring).

    gridpoints : int -- toppra's grid on the path
    margin : float -- velocity and acceleration limits are given to toppra this far (relative)
        below the limits (toppra reduces its squared velocities by up to 1e-4 relative)
    """

    gridpoints: int = 100
    margin: float = 0.01
    name: str = "toppra"

    def plan(self, request: MoveRequest) -> Move:
        started, rest = begin(request, self.name)
        if rest is not None:
            return rest
        report, first = None, None
        for torque_margin in TORQUE_MARGINS:
            profile, info = self._attempt(request, torque_margin)
            first = first or (profile, info)
            report = validate_trajectory(profile, request.robot, request.limits,
                                         request.current_q, request.target_q)
            if report.ok:
                return finish(request, profile, self.name, "optimal", started, info,
                              report=report)
            if not all(v.kind == "torque" for v in report.violations):
                raise limit_violation(request, self.name, report)
            logger.info("toppra: torque margin %g not enough, retrying", torque_margin)
        # the filter moved the torque peaks (a low jerk limit: a wide filter): slow the first
        # attempt down in time instead, which scales M qdd + H by 1 / k^2 exactly
        profile, info = first
        profile, k, report = scale_for_torque(request, profile, self.name)
        info = {**info, "time_scale": k}
        return finish(request, profile, self.name, f"time_scaled_for_torque (k = {k:.6g})",
                      started, info, report=report)

    def _attempt(self, request: MoveRequest, torque_margin: float) -> tuple[Profile, dict]:
        cls = _classes()
        tp, lim = cls["tp"], request.limits
        delta = request.distance
        moving = np.abs(delta) > 0
        keep = 1.0 - self.margin
        v_f = float(np.min(lim.velocity[moving] / np.abs(delta[moving]))) * keep
        a_f = float(np.min(lim.acceleration[moving] / np.abs(delta[moving]))) * keep
        j_f = float(np.min(lim.jerk[moving] / np.abs(delta[moving])))
        a_use = best_path_acceleration(v_f, a_f, j_f)
        # path length S: toppra's x = s'^2 of order one at the peak velocity
        peak = min(v_f, math.sqrt(a_use))
        length = 1.0 / peak
        d = delta / length
        path = cls["path"](request.current_q, d, length)
        scale_a = a_use / a_f  # fraction of the acceleration limit toppra may use
        constraints = [
            tp.constraint.JointVelocityConstraint(lim.velocity * keep),
            tp.constraint.JointAccelerationConstraint(lim.acceleration * keep * scale_a),
            cls["torque"](request.robot, lim.torque * (1.0 - torque_margin)),
        ]
        grid = np.linspace(0.0, length, self.gridpoints + 1)
        algo = tp.algorithm.TOPPRA(constraints, path, gridpoints=grid, solver_wrapper="seidel")
        _, sd, _, _ = algo.compute_parameterization(0, 0, return_data=True)
        if sd is None or not np.all(np.isfinite(sd)) or np.any(sd[1:-1] <= 0):
            raise infeasible(request, self.name, "toppra found no parameterisation")
        sigma = _sigma_from_toppra(np.asarray(sd, float), length)
        width = float(sigma.sdd.max() - sigma.sdd.min()) / j_f
        q0 = request.current_q

        def evaluate(t):
            t = np.asarray(t, dtype=float)
            now, before = sigma.integral(t), sigma.integral(t - width)
            f = [(a - b) / width for a, b in zip(now, before, strict=True)]
            return (q0 + f[0][:, None] * delta, f[1][:, None] * delta,
                    f[2][:, None] * delta, f[3][:, None] * delta)

        knots = merge_knots(sigma.t, sigma.t + width)
        info = {"toppra_time_s": float(sigma.t[-1]), "filter_s": width,
                "torque_margin": torque_margin, "path_acceleration_fraction": scale_a}
        return profile_from_function(evaluate, knots), info
