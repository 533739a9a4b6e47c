"""Typed errors of rivetplan; every one carries the offending values.

`RivetplanError` is the root. The service maps each type to one HTTP status.
"""

from __future__ import annotations

from typing import Any


class RivetplanError(Exception):
    """Root of every error rivetplan raises on purpose.

    Parameters
    ----------
    message : str
        One sentence that names the offending value.
    details : list of dict
        Machine-readable entries (which field, which hole, which value).
    """

    code = "rivetplan_error"

    def __init__(self, message: str, details: list[dict[str, Any]] | None = None):
        super().__init__(message)
        self.message = message
        self.details = list(details or [])


class InvalidParameterError(RivetplanError, ValueError):
    """A model, gun, limit or request parameter has an invalid value."""

    code = "invalid_request"


class UnreachableError(RivetplanError):
    """A point or hole cannot be reached by the arm."""

    code = "unreachable"


class InfeasibleMotionError(RivetplanError):
    """No move holds the limits, or a backend could not produce one."""

    code = "infeasible"


class LimitViolation(InfeasibleMotionError):
    """A produced move or trajectory breaks a limit; carries the replayable inputs."""

    code = "infeasible"


class MapFileError(RivetplanError):
    """A vibration-map file is missing, truncated, corrupt, or built for other inputs."""

    code = "map_file_error"


class TooLargeError(RivetplanError):
    """A request whose estimated work (holes, samples, duration) is above a configured limit;
    details name the estimate and the limit."""

    code = "too_large"
