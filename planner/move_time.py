"""Duration of the time-optimal, synchronised, rest-to-rest move between joint configurations.

Each joint runs the classic seven-segment jerk-limited profile (jerk +-j, acceleration up to a,
velocity up to v). For a rest-to-rest move of distance D = |q_to - q_from| >= 0 its minimum time
is, with the acceleration phase to a peak velocity vp lasting

    Ta(vp) = vp / a + a / j          if vp >= a^2 / j  (acceleration limit reached)
    Ta(vp) = 2 sqrt(vp / j)          otherwise          (triangular acceleration)

and covering vp Ta(vp) / 2 (so accelerating and braking cover vp Ta(vp)):

* D >= v Ta(v)           (velocity limit reached, cruise):   T = Ta(v) + D / v
* 2 a^3 / j^2 <= D       (acceleration, not velocity, reached):
                          vp = (sqrt(a^4 / j^2 + 4 a D) - a^2 / j) / 2,  T = 2 (vp / a + a / j)
* otherwise              (neither reached):                   T = 4 (D / (2 j))^(1/3)

A rest-to-rest joint can be slowed to any longer duration, so the synchronised move (every
joint starting and arriving together, ruckig's `Synchronization.Time`) lasts the maximum of the
per-joint minimum times. `ruckig_duration` asks ruckig itself, the independent answer tests use.
"""

from __future__ import annotations

import logging

import numpy as np

from dynamics.robot import N_DOF, Limits
from planner.errors import InvalidParameterError

__all__ = ["joint_min_time", "move_time", "move_time_matrix", "ruckig_duration"]

log = logging.getLogger(__name__)

_BLOCK_ELEMENTS = 100_000  # configuration pairs per block of a move-time matrix


def joint_min_time(
    distance: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, jerk: np.ndarray
) -> np.ndarray:
    """Minimum time of a rest-to-rest jerk-limited move of one joint, element-wise.

    Parameters
    ----------
    distance : ndarray, any shape, [rad]
        Move length; the absolute value is taken.
    velocity, acceleration, jerk : ndarray, broadcastable to `distance`, [rad/s], [rad/s^2],
        [rad/s^3]
        Limits, all > 0 (not checked here: `Limits` checks them).

    Returns
    -------
    ndarray, the broadcast shape, [s]
    """
    args = [np.asarray(x, dtype=float) for x in (distance, velocity, acceleration, jerk)]
    scalar = np.broadcast_shapes(*(x.shape for x in args)) == ()
    d, v, a, j = (x.reshape(1) for x in args) if scalar else args
    d = np.abs(d)
    a2_j = a * a / j
    ta_v = np.where(v >= a2_j, v / a + a / j, 2.0 * np.sqrt(v / j))
    # in place, one branch at a time: this runs on (n, n) blocks of cost matrices
    t = np.divide(d, v, out=np.empty(np.broadcast_shapes(d.shape, v.shape, a.shape, j.shape)))
    t += ta_v  # cruise
    t_acc = 4.0 * a * d
    t_acc += a2_j * a2_j
    np.sqrt(t_acc, out=t_acc)
    t_acc -= a2_j
    t_acc /= a
    t_acc += 2.0 * a / j  # = 2 (vp / a + a / j)
    d_cruise = v * ta_v  # the velocity limit is reached from here on
    np.copyto(t, t_acc, where=d < d_cruise)
    t_jerk = d * (32.0 / j)
    np.cbrt(t_jerk, out=t_jerk)  # = 4 (d / 2j)^(1/3)
    np.copyto(t, t_jerk, where=d < np.minimum(d_cruise, 2.0 * a * a2_j / j))
    return t[0] if scalar else t


def _as_q(q, name: str) -> np.ndarray:
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != N_DOF:
        raise InvalidParameterError(
            f"{name} must have shape (..., {N_DOF}), got {arr.shape}",
            [{"field": name, "shape": list(arr.shape)}],
        )
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        idx = tuple(int(i) for i in bad[0])
        raise InvalidParameterError(
            f"{name}{list(idx)} must be finite, got {float(arr[idx])!r}",
            [{"field": name, "index": list(idx), "value": float(arr[idx])}],
        )
    return arr


def _check_limits(limits: Limits) -> None:
    if not isinstance(limits, Limits):
        raise InvalidParameterError(
            f"limits must be a dynamics.robot.Limits, got {type(limits).__name__}",
            [{"field": "limits"}],
        )


def move_time(q_from, q_to, limits: Limits) -> np.ndarray:
    """Duration of the synchronised time-optimal rest-to-rest move from `q_from` to `q_to`.

    Parameters
    ----------
    q_from : ndarray, shape (n, 3) or (3,), [rad]
    q_to : ndarray, broadcastable against `q_from`, [rad]
    limits : Limits
        velocity [rad/s], acceleration [rad/s^2] and jerk [rad/s^3] are used.

    Returns
    -------
    ndarray, shape (n,) -- the broadcast shape without its last axis, () for two (3,) --, [s]
        Equal to ruckig's `Trajectory.duration` for the same rest-to-rest input.
    """
    _check_limits(limits)
    q0 = _as_q(q_from, "q_from")
    q1 = _as_q(q_to, "q_to")
    t = joint_min_time(q1 - q0, limits.velocity, limits.acceleration, limits.jerk)
    return t.max(axis=-1)


def move_time_matrix(configs, limits: Limits, targets=None) -> np.ndarray:
    """Move time between every pair of configurations.

    Parameters
    ----------
    configs : ndarray, shape (n, 3), [rad]
    limits : Limits
    targets : ndarray, shape (m, 3), [rad], optional
        Other end of the moves; `configs` itself when omitted.

    Returns
    -------
    ndarray, shape (n, n) -- (n, m) with `targets` --, [s]
        ``T[i, k] = move_time(configs[i], targets[k])``. Without `targets` it is exactly
        symmetric with a zero diagonal (|a - b| == |b - a| in floating point).
    """
    _check_limits(limits)
    q = _as_q(configs, "configs")
    p = q if targets is None else _as_q(targets, "targets")
    for name, arr in (("configs", q), ("targets", p)):
        if arr.ndim != 2:
            raise InvalidParameterError(
                f"{name} must have shape (n, {N_DOF}), got {arr.shape}",
                [{"field": name, "shape": list(arr.shape)}],
            )
    out = np.zeros((q.shape[0], p.shape[0]))
    step = max(1, _BLOCK_ELEMENTS // max(1, p.shape[0]))
    for r in range(0, q.shape[0], step):  # row blocks whose temporaries stay in cache
        block = out[r : r + step]
        for k in range(N_DOF):  # one joint at a time
            d = q[r : r + step, None, k] - p[None, :, k]
            t = joint_min_time(d, limits.velocity[k], limits.acceleration[k], limits.jerk[k])
            np.maximum(block, t, out=block)
    return out


def ruckig_duration(q_from, q_to, limits: Limits) -> np.ndarray:
    """The same durations as `move_time`, computed by ruckig (one call per move).

    Parameters
    ----------
    q_from : ndarray, shape (n, 3) or (3,), [rad]
    q_to : ndarray, broadcastable against `q_from`, [rad]
    limits : Limits

    Returns
    -------
    ndarray, shape (n,) or (), [s]
        `Trajectory.duration` of a rest-to-rest, time-synchronised ruckig trajectory.

    Raises
    ------
    InfeasibleMotionError
        When ruckig reports an error for a move.
    """
    import ruckig

    from planner.errors import InfeasibleMotionError

    _check_limits(limits)
    q0, q1 = np.broadcast_arrays(_as_q(q_from, "q_from"), _as_q(q_to, "q_to"))
    shape = q0.shape[:-1]
    q0 = q0.reshape(-1, N_DOF)
    q1 = q1.reshape(-1, N_DOF)
    otg = ruckig.Ruckig(N_DOF)
    inp = ruckig.InputParameter(N_DOF)
    traj = ruckig.Trajectory(N_DOF)
    inp.max_velocity = limits.velocity.tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    out = np.empty(q0.shape[0])
    for i in range(q0.shape[0]):
        inp.current_position = q0[i].tolist()
        inp.target_position = q1[i].tolist()
        result = otg.calculate(inp, traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise InfeasibleMotionError(
                f"ruckig failed ({result}) for the move {q0[i].tolist()} -> {q1[i].tolist()}",
                [{"q_from": q0[i].tolist(), "q_to": q1[i].tolist(), "result": str(result)}],
            )
        out[i] = traj.duration
    return out.reshape(shape)
