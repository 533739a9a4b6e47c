"""ruckig: the jerk-limited, time-optimal, synchronised rest-to-rest move.

ruckig (offline `calculate`) returns, per joint, a seven-phase profile of constant jerk with
the state at every phase boundary. Those are copied exactly into a `Profile` on the union of
the joints' breakpoints. ruckig knows velocity, acceleration and jerk, not torque: a move that
breaks a torque limit is either time-scaled (t -> k t, which divides M qdd + H by k^2 and leaves
gravity, so the smallest k that holds the limits follows in closed form) or refused, as the
backend is configured.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import ruckig

from dynamics.rigid_body import inverse_dynamics
from dynamics.robot import Limits, RobotModel
from planner.motion.base import check_static, finish, infeasible
from planner.motion.move import Move, Profile, merge_knots, rest_profile
from planner.motion.request import MoveRequest
from planner.validate import sample_times, validate_trajectory

logger = logging.getLogger(__name__)

SCALE_TRIES = 4  # time-scale refinements after a torque peak between samples
TORQUE_MARGIN = 5e-3  # time scaling aims this far (relative) below the torque limits


def ruckig_profile(
    current_q, target_q, velocity, acceleration, jerk, min_duration: float | None = None
) -> Profile:
    """Time-optimal synchronised rest-to-rest profile.

    current_q, target_q : ndarray, shape (3,), [rad]
    velocity, acceleration, jerk : ndarray, shape (3,), [rad/s], [rad/s^2], [rad/s^3]
    min_duration : float, [s], optional -- ruckig's minimum_duration (a slower, synchronised
        move)
    -> Profile; raises ValueError with ruckig's result code if ruckig refuses.
    """
    current_q = np.asarray(current_q, dtype=float)
    target_q = np.asarray(target_q, dtype=float)
    if np.array_equal(current_q, target_q):
        return rest_profile(current_q)
    otg = ruckig.Ruckig(3)
    inp = ruckig.InputParameter(3)
    inp.current_position = current_q.tolist()
    inp.target_position = target_q.tolist()
    inp.max_velocity = np.asarray(velocity, float).tolist()
    inp.max_acceleration = np.asarray(acceleration, float).tolist()
    inp.max_jerk = np.asarray(jerk, float).tolist()
    if min_duration is not None:
        inp.minimum_duration = float(min_duration)
    traj = ruckig.Trajectory(3)
    result = otg.calculate(inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise ValueError(f"ruckig returned {result!r}")
    return _to_profile(traj)


def _to_profile(traj) -> Profile:
    """The exact piecewise-constant-jerk Profile of a ruckig Trajectory."""
    joints = []
    for pr in traj.profiles[0]:
        bounds = np.concatenate([[0.0], np.cumsum(pr.t)])
        joints.append((bounds, np.array(pr.p), np.array(pr.v), np.array(pr.a), np.array(pr.j)))
    duration = float(traj.duration)
    knots = merge_knots(*(b[b <= duration] for b, *_ in joints), np.array([0.0, duration]))
    n = knots.size
    q, qd, qdd = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    jerk = np.zeros((n - 1, 3))
    mid = 0.5 * (knots[:-1] + knots[1:])
    for i, (bounds, p, v, a, j) in enumerate(joints):
        q[:, i], qd[:, i], qdd[:, i] = _phase_state(bounds, p, v, a, j, knots)
        k = np.clip(np.searchsorted(bounds, mid, side="right") - 1, 0, j.size - 1)
        jerk[:, i] = j[k]
    # arrival exactly as ruckig reports it (at rest on the target)
    for i, (_, p, v, a, _) in enumerate(joints):
        q[-1, i], qd[-1, i], qdd[-1, i] = p[-1], v[-1], a[-1]
    return Profile(knots, q, qd, qdd, jerk)


def _phase_state(bounds, p, v, a, j, t):
    """One joint's state at times t from its phase-boundary states (exact polynomials)."""
    k = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, j.size - 1)
    tau = t - bounds[k]
    jk = j[k]
    return (
        p[k] + (v[k] + (0.5 * a[k] + jk * tau / 6.0) * tau) * tau,
        v[k] + (a[k] + 0.5 * jk * tau) * tau,
        a[k] + jk * tau,
    )


def torque_time_scale(
    robot: RobotModel, limits: Limits, profile: Profile, margin: float = TORQUE_MARGIN
) -> float:
    """Smallest k >= 1 such that `profile.time_scaled(k)` holds the torque limits (1 - margin)
    on the validator's dense samples; inf if gravity alone breaks them on the path.

    Under t -> k t: tau = G(q) + (M qdd + H) / k^2 (H is quadratic in qd).
    """
    t = sample_times(profile)
    q, qd, qdd, _ = profile.evaluate(t)
    n = t.size
    both = inverse_dynamics(
        robot, np.vstack([q, q]), np.vstack([qd, 0 * qd]), np.vstack([qdd, 0 * qdd])
    )
    g = both[n:]
    d = both[:n] - g
    cap = limits.torque * (1.0 - margin)
    room = np.where(d > 0, cap - g, cap + g)  # how much dynamic torque the sign allows
    if np.any(np.abs(g) >= cap):
        return math.inf
    need = float((np.abs(d) / room).max())
    return 1.0 if need <= 1.0 else math.sqrt(need) * (1.0 + 1e-12)


@dataclass(frozen=True)
class RuckigBackend:
    """ruckig at the request's velocity, acceleration and jerk limits.

    torque : "scale" (default) time-scales a move that breaks a torque limit just enough to hold
        it (status "time_scaled_for_torque"); "raise" refuses it with LimitViolation.
    jerk_scale : float in (0, 1] -- use this fraction of the jerk limit (peer (c) lowers it)
    """

    torque: str = "scale"
    jerk_scale: float = 1.0
    name: str = "ruckig"

    def plan(self, request: MoveRequest) -> Move:
        started = time.perf_counter()
        lim = request.limits
        check_static(request, self.name)
        try:
            profile = ruckig_profile(
                request.current_q,
                request.target_q,
                lim.velocity,
                lim.acceleration,
                lim.jerk * self.jerk_scale,
            )
        except ValueError as exc:
            raise infeasible(request, self.name, str(exc)) from exc
        return self.finish_torque(request, profile, started, {"jerk_scale": self.jerk_scale})

    def finish_torque(
        self,
        request: MoveRequest,
        profile: Profile,
        started: float,
        info: dict | None = None,
        status: str = "optimal",
    ) -> Move:
        """Hold the torque limits by time scaling (or refuse), then validate and wrap."""
        info = dict(info or {})
        if self.torque == "scale" and profile.duration > 0:
            # ruckig holds velocity, acceleration and jerk exactly and moves every joint
            # monotonically (rest to rest), so torque is the one limit left to hold
            profile, k, report = scale_for_torque(request, profile, self.name)
            if k > 1.0:
                info["time_scale"] = k
                status = f"time_scaled_for_torque (k = {k:.6g})"
            return finish(request, profile, self.name, status, started, info, report=report)
        return finish(request, profile, self.name, status, started, info)


def scale_for_torque(request: MoveRequest, profile: Profile, backend: str):
    """Slow `profile` down (t -> k t) just enough to hold the torque limits on the
    validator's samples -> (profile, k, ValidationReport of it or None if k = 1).

    Raises InfeasibleMotionError when gravity alone breaks a limit on the path.
    """
    k = torque_time_scale(request.robot, request.limits, profile)
    if not math.isfinite(k):
        raise infeasible(request, backend, "gravity alone breaks a torque limit on the path")
    report = None
    for _ in range(SCALE_TRIES):
        if k <= 1.0:
            break
        report = validate_trajectory(profile.time_scaled(k), request.robot, request.limits,
                                     request.current_q, request.target_q)
        if report.ok or any(v.kind != "torque" for v in report.violations):
            break
        # a peak between the samples k was computed on: slow down a little more
        k *= math.sqrt(1.0 + max(v.excess for v in report.violations) + TORQUE_MARGIN)
        report = None
    return (profile.time_scaled(k) if k > 1.0 else profile), k, report
