"""The planner's errors: the core's typed errors plus the ones only holes and plans raise."""

from __future__ import annotations

from dynamics.errors import (
    InfeasibleMotionError,
    InvalidParameterError,
    LimitViolation,
    RivetplanError,
    TooLargeError,
    UnreachableError,
)

__all__ = [
    "InfeasibleMotionError",
    "InvalidParameterError",
    "LimitViolation",
    "PatternError",
    "PlanTimeoutError",
    "RivetplanError",
    "TooLargeError",
    "UnreachableError",
]


class PatternError(InvalidParameterError):
    """A hole pattern is malformed; details name the hole (id or index) and the field."""

    code = "invalid_request"


class PlanTimeoutError(RivetplanError):
    """A plan ran past its time limit."""

    code = "timeout"
