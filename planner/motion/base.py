"""What every backend shares: the interface, the validated hand-off and the typed failures."""

from __future__ import annotations

import logging
import time
from typing import Any, Protocol

import numpy as np

from dynamics.response import TargetModes
from dynamics.rigid_body import casadi_dynamics
from planner.errors import InfeasibleMotionError
from planner.motion.move import Arrival, Move, Profile, residual_of, rest_profile
from planner.motion.request import MoveRequest
from planner.validate import ValidationReport, limit_violation, validate_trajectory

logger = logging.getLogger(__name__)

ZERO_MOVE_RAD = 0.0  # a move whose every joint distance is exactly this is a rest


class Backend(Protocol):
    """Times one rest-to-rest move. Built once, reused for many moves; picklable (caches are
    rebuilt per process)."""

    name: str

    def plan(self, request: MoveRequest) -> Move: ...


def infeasible(request: MoveRequest, backend: str, message: str, **details: Any):
    """An InfeasibleMotionError naming the backend and carrying the replayable request JSON
    (logged at INFO: a caller that cannot recover from it reports it)."""
    text = request.to_json()
    logger.info("%s: %s; request %s", backend, message, text)
    err = InfeasibleMotionError(
        f"{backend}: {message}", [{"backend": backend, **details, "request_json": text}]
    )
    err.request_json = text
    return err


def finish(
    request: MoveRequest,
    profile: Profile,
    backend: str,
    status: str,
    started: float,
    info: dict[str, Any] | None = None,
    tm: TargetModes | None = None,
    report: ValidationReport | None = None,
    residual: Arrival | None = None,
) -> Move:
    """Run the validator on a profile and wrap it as a Move with its exact residual vibration;
    a profile that breaks any limit raises LimitViolation instead of being returned.

    started : float -- time.perf_counter() when the backend began (for solve_time_s)
    tm : TargetModes, optional -- the target's modes, if the backend computed them already
    report : ValidationReport, optional -- `validate_trajectory(profile, request.robot,
        request.limits, request.current_q, request.target_q)` if the backend ran it on this
        very profile already (it is not run twice)
    residual : Arrival, optional -- `residual_of(request, profile, tm)`, if the backend
        computed it already
    """
    if report is None:
        report = validate_trajectory(profile, request.robot, request.limits,
                                     request.current_q, request.target_q)
    if not report.ok:
        raise limit_violation(request, backend, report)
    if residual is None:
        residual = residual_of(request, profile, tm)
    return Move(
        request=request,
        profile=profile,
        backend=backend,
        status=status,
        residual=residual,
        solve_time_s=time.perf_counter() - started,
        info=dict(info or {}),
    )


def begin(request: MoveRequest, backend: str) -> tuple[float, Move | None]:
    """What every backend's `plan` does first -> (started, the validated rest Move when the
    move has zero length, else None): the clock starts, and `check_static` runs."""
    started = time.perf_counter()
    check_static(request, backend)
    if np.array_equal(request.current_q, request.target_q):
        return started, finish(request, rest_profile(request.current_q), backend, "optimal",
                               started)
    return started, None


def check_static(request: MoveRequest, backend: str) -> None:
    """Raise InfeasibleMotionError if gravity alone breaks a torque limit at either end (then
    no move at rest there holds the limits)."""
    grav = casadi_dynamics(request.robot).gravity
    g = np.array([grav(q).full().ravel() for q in (request.current_q, request.target_q)])
    over = np.abs(g) > request.limits.torque
    if over.any():
        end, joint = (int(i) for i in np.argwhere(over)[0])
        raise infeasible(
            request,
            backend,
            f"gravity torque {g[end, joint]:.6g} N m at the {('start', 'target')[end]} pose "
            f"exceeds the joint {joint + 1} limit {request.limits.torque[joint]:.6g} N m",
            joint=joint,
            gravity_torque=g.tolist(),
        )
