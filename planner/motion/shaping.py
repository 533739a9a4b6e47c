"""The peers a user would pick instead of the OCP (for the benchmark, and as baselines).

- `ZvdBackend`: ruckig's time-optimal move convolved with a ZVD input shaper tuned to the first
  mode at the target pose (what Klipper-style input shaping does). Three impulses, amplitudes
  (1, 2K, K^2) / (1 + K)^2 at (0, T_d / 2, T_d), K = exp(-zeta pi / sqrt(1 - zeta^2)),
  T_d = 2 pi / w_d1. The amplitudes are positive and sum to 1, so the shaped move keeps every
  velocity, acceleration and jerk limit of the unshaped one; it lasts T_d longer.
- `JerkTunedRuckigBackend`: ruckig with its jerk limit lowered, per move, just far enough that
  the residual tip amplitude at arrival is within the tolerance (what an integrator would tune
  by hand): the jerk scale steps down by `step` from 1 until the residual passes, then a
  bisection between the last failing and the first passing scale finds the highest passing one
  on that bracket.

Both hold the torque limits as the ruckig backend does (time scaling of the unshaped move) and
return only validated moves.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from dynamics.response import target_modes
from planner.motion.base import check_static, finish, infeasible
from planner.motion.move import (
    Move,
    Profile,
    fast_target_modes,
    merge_knots,
    profile_from_function,
    residual_of,
)
from planner.motion.request import MoveRequest
from planner.motion.ruckig_backend import ruckig_profile, torque_time_scale
from planner.validate import validate_trajectory


def zvd_impulses(omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """ZVD shaper for one mode: (times [s] (3,), amplitudes (3,), summing to 1)."""
    k = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    td = 2.0 * math.pi / (omega * math.sqrt(1.0 - zeta**2))
    amp = np.array([1.0, 2.0 * k, k * k]) / (1.0 + k) ** 2
    return np.array([0.0, td / 2.0, td]), amp


def ei_impulses(omega: float, zeta: float, v: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Extra-insensitive (EI) shaper for one mode, vibration limit v (5 %): (times [s] (3,),
    amplitudes (3,), summing to 1); Singer and Seering's three-impulse form, its impulse
    times at half periods of the damped mode."""
    td = 2.0 * math.pi / (omega * math.sqrt(1.0 - zeta**2))
    amp = np.array([(1.0 + v) / 4.0, (1.0 - v) / 2.0, (1.0 + v) / 4.0])
    return np.array([0.0, td / 2.0, td]), amp


def convolve(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]):
    """Two shapers in series (a two-mode shaper): every impulse pair, times added, amplitudes
    multiplied."""
    times = (a[0][:, None] + b[0][None, :]).ravel()
    amps = (a[1][:, None] * b[1][None, :]).ravel()
    return times, amps


SHAPERS = ("zvd", "zvd_mean", "zvd_two", "ei", "ei_mean")


def shaper(kind: str, omega: np.ndarray, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """The impulses of a shaper tuned to the target's modes omega (3,) [rad/s]: "zvd" (mode 1),
    "zvd_mean" (the mean of modes 1 and 2, which sit close together), "zvd_two" (ZVD on mode
    1 and ZVD on mode 2 in series), "ei" (mode 1), "ei_mean" (mean of modes 1 and 2)."""
    w1, w2 = float(omega[0]), float(omega[1])
    if kind == "zvd":
        return zvd_impulses(w1, zeta)
    if kind == "zvd_mean":
        return zvd_impulses(0.5 * (w1 + w2), zeta)
    if kind == "zvd_two":
        return convolve(zvd_impulses(w1, zeta), zvd_impulses(w2, zeta))
    if kind == "ei":
        return ei_impulses(w1, zeta)
    if kind == "ei_mean":
        return ei_impulses(0.5 * (w1 + w2), zeta)
    raise ValueError(f"unknown shaper {kind!r}; one of {SHAPERS}")


def shaped(profile: Profile, times: np.ndarray, amplitudes: np.ndarray) -> Profile:
    """The convolution of a rest-to-rest profile with impulses: sum_i A_i q(t - t_i)."""

    def evaluate(t):
        t = np.asarray(t, dtype=float)
        out = [np.zeros((t.size, 3)) for _ in range(4)]
        for ti, ai in zip(times, amplitudes, strict=True):
            for acc, part in zip(out, profile.evaluate(t - ti), strict=True):
                acc += ai * part
        # a copy not yet started rests at the start (evaluate clamps t: q(0), zero rates)
        return tuple(out)

    knots = merge_knots(*(profile.knots + ti for ti in times))
    return profile_from_function(evaluate, knots)


@dataclass(frozen=True)
class ZvdBackend:
    """ruckig + input shaping tuned to the target pose's modes (peer (b)); `kind` one of
    SHAPERS (default ZVD on the first mode)."""

    name: str = "zvd"
    max_tries: int = 40
    kind: str = "zvd"

    def plan(self, request: MoveRequest) -> Move:
        started = time.perf_counter()
        check_static(request, self.name)
        lim = request.limits
        base = ruckig_profile(request.current_q, request.target_q, lim.velocity,
                              lim.acceleration, lim.jerk)
        tm = target_modes(request.robot, request.target_q)
        times, amp = shaper(self.kind, tm.omega, request.options.zeta)
        if base.duration == 0:
            return finish(request, base, self.name, "shaped", started)
        k = 1.0
        for _ in range(self.max_tries):
            move = shaped(base.time_scaled(k), times, amp)
            report = validate_trajectory(move, request.robot, lim, request.current_q,
                                         request.target_q)
            if report.ok:
                status = "shaped" if k == 1.0 else f"shaped (base time-scaled k = {k:.6g})"
                return finish(request, move, self.name, status, started,
                              {"shaper_s": float(times[-1]), "time_scale": k}, tm, report)
            if not all(v.kind == "torque" for v in report.violations):
                break
            k_need = torque_time_scale(request.robot, lim, move)
            if not math.isfinite(k_need):
                break
            k *= max(k_need, 1.01)
        raise infeasible(request, self.name, "no shaped move holds the limits")


@dataclass(frozen=True)
class JerkTunedRuckigBackend:
    """ruckig with the jerk limit lowered per move until the arrival residual is within the
    tolerance (peer (c))."""

    name: str = "ruckig_jerk"
    step: float = 0.98  # fine: the low-residual windows in the jerk scale are narrow
    min_scale: float = 0.05  # slower than this is slower than waiting
    bisections: int = 12

    def plan(self, request: MoveRequest) -> Move:
        started = time.perf_counter()
        check_static(request, self.name)
        tm = fast_target_modes(request.robot, request.target_q)
        tol = request.options.settle_tolerance_m

        lim = request.limits
        torque_scaled = [False]

        def candidate(scale: float) -> tuple[Profile, float]:
            prof = ruckig_profile(request.current_q, request.target_q, lim.velocity,
                                  lim.acceleration, lim.jerk * scale)
            if torque_scaled[0] and prof.duration > 0:
                k = torque_time_scale(request.robot, lim, prof)
                if not math.isfinite(k):
                    raise infeasible(request, self.name, "gravity alone breaks a torque limit")
                prof = prof.time_scaled(k) if k > 1.0 else prof
            # the model of record from the departure state (the ringing it starts in)
            res = residual_of(request, prof, tm)
            return prof, res.tip_amplitude, prof.duration + res.settle_time(tol)

        for _ in range(2):  # first without torque scaling (cheap); again with it if needed
            scale, prof = self._search(candidate, tol, request)
            if prof.duration == 0 or torque_time_scale(request.robot, lim, prof) <= 1.0:
                break
            torque_scaled[0] = True
        status = f"jerk scale {scale:.4g}" + (" (time-scaled for torque)" * torque_scaled[0])
        return finish(request, prof, self.name, status, started, {"jerk_scale": scale})

    def _search(self, candidate, tol: float, request: MoveRequest) -> tuple[float, Profile]:
        """Step the jerk scale down (fine steps: the low-residual windows are narrow) until the
        residual passes, keeping the scale with the earliest ready-to-fire time seen; bisect
        towards a passing scale's faster neighbour. When no scale passes (a ringing too large
        to cancel by slowing down), the earliest-ready one is taken and the arm waits."""
        scale = 1.0
        prof, tip, ready = candidate(scale)
        best = (ready, scale, prof)
        failing = None
        while tip > tol and scale > self.min_scale:
            failing = scale
            scale *= self.step
            prof, tip, ready = candidate(scale)
            if ready < best[0]:
                best = (ready, scale, prof)
        if tip > tol:
            return best[1], best[2]
        if failing is not None:
            lo, hi = scale, failing  # lo passes, hi fails
            for _ in range(self.bisections):
                mid = 0.5 * (lo + hi)
                p_mid, t_mid, _ = candidate(mid)
                if t_mid <= tol:
                    lo, prof = mid, p_mid
                else:
                    hi = mid
            scale = lo
        return scale, prof
