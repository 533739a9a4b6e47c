"""The timed move every backend returns: piecewise-constant jerk, exact at any time.

Every backend (ruckig, toppra after its jerk filter, the OCP, the shaped peers) produces joint
trajectories whose jerk is constant between breakpoints, so one representation holds them all
exactly: the state (q, qd, qdd) at every breakpoint and the jerk on every segment. Between
breakpoints, with tau = t - t_k:

    q(t) = q_k + qd_k tau + qdd_k tau^2 / 2 + j_k tau^3 / 6   (and its derivatives).

Acceleration is piecewise linear, so the motion-induced residual vibration computed from the
breakpoints (`dynamics.response.motion_response`) is exact.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynamics.modal import generalized_modes
from dynamics.propagation import motion_vibration
from dynamics.response import MotionResponse, TargetModes, residual_from_state
from dynamics.rigid_body import casadi_dynamics
from dynamics.robot import RobotModel
from planner.motion.request import MoveRequest

State = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
KNOT_MERGE_S = 1e-12  # [s] breakpoints closer than this are one breakpoint


@dataclass(frozen=True)
class Profile:
    """Piecewise-constant-jerk joint trajectory.

    knots : ndarray, shape (K + 1,), [s] -- increasing breakpoints, knots[0] = 0
    q, qd, qdd : ndarray, shape (K + 1, 3), [rad], [rad/s], [rad/s^2] -- state at the knots
    jerk : ndarray, shape (K, 3), [rad/s^3] -- constant on each segment
    """

    knots: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    jerk: np.ndarray

    @property
    def duration(self) -> float:
        """[s]"""
        return float(self.knots[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        """The knots, [s] (the name the validator looks for)."""
        return self.knots

    def evaluate(self, t) -> State:
        """q, qd, qdd, jerk at times t, shape (m,), [s]; each shape (m, 3).

        Outside [0, duration] the arm rests at its start or end pose (zero rates and jerk). On
        a breakpoint the segment that starts there is used (the jerk is right-continuous).
        """
        raw = np.atleast_1d(np.asarray(t, dtype=float))
        duration = self.duration
        # np.minimum / np.maximum: np.clip's Python wrapper costs more than the work here
        t = np.minimum(np.maximum(raw, 0.0), duration)
        if self.jerk.shape[0] == 0:
            rest = np.broadcast_to(self.q[0], (t.size, 3)).copy()
            zero = np.zeros((t.size, 3))
            return rest, zero, zero.copy(), zero.copy()
        k = np.searchsorted(self.knots, t, side="right") - 1
        k = np.minimum(np.maximum(k, 0), self.jerk.shape[0] - 1)
        tau = (t - self.knots[k])[:, None]
        j, qdd = self.jerk[k], self.qdd[k]
        qd = self.qd[k]
        a = qdd + j * tau
        v = qd + (qdd + 0.5 * j * tau) * tau
        p = self.q[k] + (qd + (0.5 * qdd + j * tau / 6.0) * tau) * tau
        out = ((raw < 0) | (raw > duration))[:, None]
        if out.any():  # at rest: the stored start or end state, no jerk
            end = (raw > duration)[:, None]
            p = np.where(out, np.where(end, self.q[-1], self.q[0]), p)
            v = np.where(out, np.where(end, self.qd[-1], self.qd[0]), v)
            a = np.where(out, np.where(end, self.qdd[-1], self.qdd[0]), a)
        return p, v, a, np.where(out, 0.0, j)

    def evaluate_left(self, t) -> State:
        """Like `evaluate`, but on a breakpoint the segment that ends there (left limits)."""
        t = np.minimum(np.maximum(np.atleast_1d(np.asarray(t, dtype=float)), 0.0),
                       self.duration)
        if self.jerk.shape[0] == 0:
            return self.evaluate(t)
        k = np.searchsorted(self.knots, t, side="left") - 1
        k = np.minimum(np.maximum(k, 0), self.jerk.shape[0] - 1)
        tau = (t - self.knots[k])[:, None]
        j = self.jerk[k]
        a = self.qdd[k] + j * tau
        v = self.qd[k] + (self.qdd[k] + 0.5 * j * tau) * tau
        p = self.q[k] + (self.qd[k] + (0.5 * self.qdd[k] + j * tau / 6.0) * tau) * tau
        return p, v, a, j.copy()

    def time_scaled(self, factor: float) -> Profile:
        """The same path run `factor` >= 1 times slower: t -> factor t (qd / k, qdd / k^2...)."""
        k = float(factor)
        return Profile(
            self.knots * k, self.q.copy(), self.qd / k, self.qdd / k**2, self.jerk / k**3
        )


def merge_knots(*knot_sets: np.ndarray) -> np.ndarray:
    """Sorted union of breakpoint sets, [s]; breakpoints within KNOT_MERGE_S are merged."""
    t = np.sort(np.concatenate([np.asarray(k, dtype=float).ravel() for k in knot_sets]))
    if t.size == 0:
        return t
    keep = np.concatenate([[True], np.diff(t) > KNOT_MERGE_S])
    out = t[keep]
    out[-1] = t[-1]  # the last breakpoint keeps the true duration
    return out


def profile_from_function(evaluate: Callable[[np.ndarray], State], knots) -> Profile:
    """Sample an exact piecewise-constant-jerk trajectory at a superset of its breakpoints.

    evaluate : t (m,) [s] -> (q, qd, qdd, jerk), each (m, 3), exact (e.g. a sum of shifted
        profiles); knots : ndarray, (K + 1,), [s], containing every breakpoint of `evaluate`.
    """
    knots = np.asarray(knots, dtype=float)
    q, qd, qdd, _ = evaluate(knots)
    if knots.size < 2:
        return Profile(knots, q, qd * 0.0, qdd * 0.0, np.zeros((0, 3)))
    mid = 0.5 * (knots[:-1] + knots[1:])
    jerk = evaluate(mid)[3]
    return Profile(knots, q, qd, qdd, jerk)


def rest_profile(q: np.ndarray) -> Profile:
    """A zero-length move: the arm rests at q, shape (3,), [rad]."""
    z = np.zeros((1, 3))
    return Profile(
        np.zeros(1), np.asarray(q, float).reshape(1, 3).copy(), z, z.copy(), np.zeros((0, 3))
    )


@dataclass(frozen=True, eq=False)
class Move:
    """A timed rest-to-rest move, as a backend returned it (after the validator passed it).

    request : MoveRequest -- the inputs (replayable: `request.to_json()`)
    profile : Profile -- the joint trajectory
    backend : str -- "ruckig", "toppra", "ocp", or a peer ("ruckig_wait", "zvd", "ruckig_jerk")
    status : str -- how it was made: "optimal", "optimal_fine" (OCP: refined by the fine LP,
        `fire_lp`), "warm_start_optimal" (OCP: ruckig's move was optimal to within its gap),
        "time_scaled_for_torque (k = ...)", "shaped", "jerk scale ...", or
        "ocp_fallback (<why>); ruckig <its status>" (then backend is "ruckig"; "zvd" for a
        robust move)
    residual : MotionResponse -- motion-induced vibration at arrival (modes at the target)
    solve_time_s : float, [s] -- wall time the backend spent
    info : dict -- backend details (iterations, objective, the limit margins used...)
    """

    request: MoveRequest
    profile: Profile
    backend: str
    status: str
    residual: MotionResponse
    solve_time_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Move time, [s]."""
        return self.profile.duration

    @property
    def knots(self) -> np.ndarray:
        """Breakpoints, shape (K + 1,), [s]."""
        return self.profile.knots

    @property
    def breakpoints(self) -> np.ndarray:
        """Same as `knots` (the name the validator looks for)."""
        return self.profile.knots

    def evaluate(self, t) -> State:
        """q [rad], qd [rad/s], qdd [rad/s^2], jerk [rad/s^3] at t (m,), [s]; each (m, 3)."""
        return self.profile.evaluate(t)

    def evaluate_left(self, t) -> State:
        """Like `evaluate`, with left limits on the breakpoints."""
        return self.profile.evaluate_left(t)

    def settle_time(self, tolerance_m: float | None = None) -> float:
        """Time after arrival until the residual tip envelope stays below the tolerance, [s]
        (default: the request's settle tolerance)."""
        tol = self.request.options.settle_tolerance_m if tolerance_m is None else tolerance_m
        return self.residual.settle_time(tol)

    def ready_time(self, tolerance_m: float | None = None) -> float:
        """Move time plus settle time: when the gun may fire, [s]."""
        return self.duration + self.settle_time(tolerance_m)

    def summary(self) -> dict[str, Any]:
        """A JSON-ready one-line description (for logs and benchmarks)."""
        return {
            "backend": self.backend,
            "status": self.status,
            "duration_s": self.duration,
            "residual_tip_m": self.residual.tip_amplitude,
            "residual_energy_j": self.residual.energy,
            "settle_time_s": self.settle_time(),
            "solve_time_s": self.solve_time_s,
        }


def fast_target_modes(robot: RobotModel, q_target) -> TargetModes:
    """`dynamics.response.target_modes` with M and J from the CasADi twin of the dynamics
    (equal to the numpy ones to rounding; several times faster for one pose)."""
    dyn = casadi_dynamics(robot)
    q = np.asarray(q_target, dtype=float)
    mass = dyn.mass_matrix(q).full()
    mass = 0.5 * (mass + mass.T)
    modes = generalized_modes(mass, robot.stiffness)
    return TargetModes(modes.omega, modes.shapes, mass, dyn.jacobian(q).full())


@dataclass(frozen=True)
class Arrival(MotionResponse):
    """The vibration a move arrives with under the model of record (modes following q(t),
    `dynamics.propagation`), from the request's departure state; the MotionResponse fields
    are in the target's modes.

    state : ndarray, shape (6,), [rad, rad/s] -- (d, d') at arrival
    transition : ndarray, shape (6, 6) -- the arrival's dependence on the departure state:
        from another departure state x0', the arrival is state + transition @ (x0' - x0)
    """

    state: np.ndarray
    transition: np.ndarray

    def from_departure(self, tm: TargetModes, x0_planned, x0_true) -> Arrival:
        """The arrival had the move started in x0_true (6,) instead of x0_planned (6,)."""
        state = self.state + self.transition @ (np.asarray(x0_true) - np.asarray(x0_planned))
        return arrival_from_state(tm, self.zeta, state, self.transition)


def arrival_from_state(tm: TargetModes, zeta: float, state, transition) -> Arrival:
    """Arrival from (d, d') (6,) at the target whose modes are tm."""
    state = np.asarray(state, dtype=float)
    p = tm.participation
    res = residual_from_state(tm, zeta, p @ state[:3], p @ state[3:])
    return Arrival(**res.__dict__, state=state, transition=np.asarray(transition))


def residual_of(request: MoveRequest, profile: Profile, tm: TargetModes | None = None,
                ) -> Arrival:
    """The vibration of `profile` at arrival, from the request's departure state, under the
    model of record (piecewise-frozen modes along q(t)); the envelope in the target's modes
    (`tm` if the caller has them already)."""
    tm = tm or fast_target_modes(request.robot, request.target_q)
    vib = motion_vibration(request.robot, request.options.zeta, profile,
                           request.current_state)
    return arrival_from_state(tm, request.options.zeta, vib.final, vib.transition)
