"""Timing one rest-to-rest move: ruckig, toppra, or the vibration-aware OCP (the default).

>>> from planner.motion import MoveRequest, plan_move
>>> move = plan_move(MoveRequest(robot, current_q, target_q))        # doctest: +SKIP
>>> q, qd, qdd, jerk = move.evaluate(t)                                # doctest: +SKIP
>>> move.duration, move.residual.tip_amplitude, move.settle_time()    # doctest: +SKIP

Every returned move has passed `planner.validate` (velocity, acceleration, jerk and torque
limits, continuity, start and end); a backend that cannot produce one raises a typed error
(`InfeasibleMotionError`, `LimitViolation`) carrying the request's replayable JSON. Backends
are small frozen objects holding their configuration only: build them once, reuse them, pickle
them into worker processes (solver caches are rebuilt per process).
"""

from __future__ import annotations

import logging
from functools import partial

from planner.motion.base import Backend, infeasible
from planner.motion.move import Move, Profile
from planner.motion.ocp import OcpBackend
from planner.motion.request import MoveOptions, MoveRequest
from planner.motion.ruckig_backend import RuckigBackend
from planner.motion.shaping import JerkTunedRuckigBackend, ZvdBackend
from planner.motion.toppra_backend import ToppraBackend

__all__ = [
    "BACKENDS",
    "Backend",
    "JerkTunedRuckigBackend",
    "Move",
    "MoveOptions",
    "MoveRequest",
    "OcpBackend",
    "Profile",
    "RuckigBackend",
    "ToppraBackend",
    "ZvdBackend",
    "get_backend",
    "plan_move",
]

BACKENDS = {
    "ocp": OcpBackend,
    "ruckig": RuckigBackend,
    "toppra": ToppraBackend,
    "zvd": ZvdBackend,
    "zvd_two": partial(ZvdBackend, name="zvd_two", kind="zvd_two"),
    "ei_mean": partial(ZvdBackend, name="ei_mean", kind="ei_mean"),
    "ruckig_jerk": JerkTunedRuckigBackend,
}
_DEFAULTS: dict[str, Backend] = {}


def get_backend(name: str) -> Backend:
    """The shared default instance of a backend by name (one of BACKENDS)."""
    if name not in BACKENDS:
        from planner.errors import InvalidParameterError

        raise InvalidParameterError(
            f"unknown motion backend {name!r}; one of {sorted(BACKENDS)}",
            [{"field": "backend", "value": name}],
        )
    if name not in _DEFAULTS:
        _DEFAULTS[name] = BACKENDS[name]()
    return _DEFAULTS[name]


def plan_move(request: MoveRequest, backend: str | Backend = "ocp") -> Move:
    """Time one rest-to-rest move with a backend (a name or a backend object).

    A numerical failure inside a backend (ruckig's, toppra's, IPOPT's or numpy's own
    exceptions: a singular matrix, an overflow, limits its solver cannot represent) becomes an
    `InfeasibleMotionError` naming the backend, the exception and the limits.
    """
    from planner.errors import RivetplanError

    b = get_backend(backend) if isinstance(backend, str) else backend
    try:
        return b.plan(request)
    except RivetplanError:
        raise
    except Exception as exc:  # ruckig.RuckigError, casadi's RuntimeError, LinAlgError, ...
        logging.getLogger(__name__).warning("%s failed numerically", getattr(b, "name", backend),
                                            exc_info=True)
        raise infeasible(request, getattr(b, "name", str(backend)),
                         f"the solver failed under these limits ({type(exc).__name__}: "
                         f"{str(exc)[:200] or 'no message'})",
                         error=type(exc).__name__, limits=request.limits.to_dict()) from exc
