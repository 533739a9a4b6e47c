"""Bounded, JSON-ready views of a plan for the web page (GET /v1/plans/{id}/series and /arm).

The page must stay responsive for a 30-minute plan, so nothing here ships the 1 kHz samples:
- `channel_series`: every channel over a time window, reduced to at most `points` rows by a
  min/max envelope (two rows per bucket, each column's minimum and maximum in the order they
  occur), so every impact spike still shows at any zoom;
- `arm_frames`: the arm's joint origins and tool point at evenly spaced times (the core's
  forward kinematics), and every hole of the request in the base frame.

The numbers come from the core (`PlanTrajectory.sample`, `dynamics.kinematics.chain`,
`PanelFrame.points_to_base`); this module only selects and reduces them.
"""

from __future__ import annotations

import math

import numpy as np

from dynamics.kinematics import chain, jacobian
from dynamics.robot import RobotModel
from planner.pattern import pattern_from_dict
from planner.trajectory import MAX_RATE_HZ, MIN_RATE_HZ, PlanTrajectory, Trajectory

SERIES_MAX_SAMPLES = 100_000  # a plan is sampled at min(1 kHz, this / duration) for the series
SERIES_CHANNELS = ("q", "qd", "tau_rigid", "tau_gravity", "tau_impact", "tau_total",
                   "deflection")
MIN_POINTS, MAX_POINTS, DEFAULT_POINTS = 100, 5000, 2000
MIN_FRAMES, MAX_FRAMES, DEFAULT_FRAMES = 2, 2000, 600


def series_rate(duration_s: float) -> float:
    """The rate [Hz] a plan of `duration_s` is sampled at for its series."""
    rate = SERIES_MAX_SAMPLES / max(duration_s, 1e-9)
    return float(min(MAX_RATE_HZ, max(MIN_RATE_HZ, rate)))


def tip_deflection(robot: RobotModel, q: np.ndarray, deflection: np.ndarray) -> np.ndarray:
    """|J(q) delta|, shape (n,), [m] (the map's peak tip deflection's quantity), for q and
    deflection, shape (n, 3), [rad]."""
    tip = np.einsum("nij,nj->ni", jacobian(robot, q), deflection)
    return np.linalg.norm(tip, axis=1)


def _envelope_rows(values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """values (n, c) -> (2 b, c): per bucket [edges[k], edges[k+1]) the column minimum and
    maximum, the earlier of the two first."""
    lo = np.minimum.reduceat(values, edges[:-1], axis=0)
    hi = np.maximum.reduceat(values, edges[:-1], axis=0)
    b = edges.size - 1
    arg_lo = np.empty((b, values.shape[1]), dtype=int)
    arg_hi = np.empty_like(arg_lo)
    for k in range(b):  # b <= MAX_POINTS / 2
        seg = values[edges[k]:edges[k + 1]]
        arg_lo[k], arg_hi[k] = seg.argmin(axis=0), seg.argmax(axis=0)
    first_is_lo = arg_lo <= arg_hi
    out = np.empty((2 * b, values.shape[1]))
    out[0::2] = np.where(first_is_lo, lo, hi)
    out[1::2] = np.where(first_is_lo, hi, lo)
    return out


def channel_series(robot: RobotModel, traj: Trajectory, t_start: float, t_end: float,
                   points: int) -> dict:
    """The channels of `traj` (sampled at `series_rate`) between t_start and t_end [s],
    at most `points` rows (all samples when there are no more than that)."""
    sel = np.flatnonzero((traj.t >= t_start) & (traj.t <= t_end))
    if sel.size == 0:  # a window between two samples: the nearest one
        sel = np.array([int(np.clip(np.searchsorted(traj.t, t_start), 0, traj.t.size - 1))])
    lo, hi = int(sel[0]), int(sel[-1]) + 1
    t = traj.t[lo:hi]
    columns = [getattr(traj, c)[lo:hi] for c in SERIES_CHANNELS]
    tip = tip_deflection(robot, traj.q[lo:hi], traj.deflection[lo:hi])[:, None]
    block = np.concatenate(columns + [tip], axis=1)
    phase = np.asarray(traj.phase)[lo:hi]
    hole = np.asarray(traj.hole)[lo:hi]
    n = t.size
    reduced = n > points
    if reduced:
        buckets = points // 2
        edges = np.linspace(0, n, buckets + 1).astype(int)
        block = _envelope_rows(block, edges)
        first, last = edges[:-1], edges[1:] - 1
        idx = np.empty(2 * buckets, dtype=int)
        idx[0::2], idx[1::2] = first, last
        t, phase, hole = t[idx], phase[idx], hole[idx]
    out = {"t_start_s": float(t_start), "t_end_s": float(t_end), "rate_hz": traj.rate_hz,
           "reduced": bool(reduced), "t": t.tolist()}
    for k, name in enumerate(SERIES_CHANNELS):
        out[name] = block[:, 3 * k:3 * k + 3].tolist()
    out["tip_deflection_m"] = block[:, -1].tolist()
    out["phase"] = phase.tolist()
    out["hole"] = hole.astype(int).tolist()
    return out


def arm_frames(robot: RobotModel, traj: PlanTrajectory, request: dict, frames: int) -> dict:
    """Joint origins and the tool point at `frames` evenly spaced plan times, and the request's
    holes in the base frame."""
    duration = traj.duration
    t = np.linspace(0.0, duration, frames) if duration > 0 else np.zeros(1)
    q, _, _, _ = traj.evaluate(t)
    st = chain(robot, q)
    points = np.concatenate([st.origin, st.tool[:, None, :]], axis=1)  # (k, 4, 3)
    pattern = pattern_from_dict({k: request[k] for k in ("holes", "frame", "gun")
                                 if k in request}, max_holes=max(len(request["holes"]), 1))
    return {"duration_s": float(duration), "t": t.tolist(),
            "q": q.tolist(), "points_m": points.tolist(),
            "hole_ids": list(pattern.ids), "hole_positions_m": pattern.positions_base().tolist()}


def check_window(t_start: float | None, t_end: float | None, duration: float):
    """The window [t_start, t_end] clipped to the plan, or None when it is empty."""
    a = 0.0 if t_start is None else max(0.0, float(t_start))
    b = duration if t_end is None else min(duration, float(t_end))
    if not (math.isfinite(a) and math.isfinite(b)) or b < a:
        return None
    return a, b
