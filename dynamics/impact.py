"""The percussive rivet gun (the paper's Sect. 5.1; MODEL.md's defaults).

F(t) = F0 sum_n s(t - n/f), n = 0 .. N-1, s(tau) = sin(pi tau / w) on [0, w), else 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dynamics.errors import InvalidParameterError

UNIT_TOLERANCE = 1e-3  # a direction whose norm is within this of 1 is normalised, else refused


def unit_vector(v, name: str) -> np.ndarray:
    """`v` normalised; refused when zero, non-finite or not within UNIT_TOLERANCE of unit length.

    v : array_like, shape (3,) -> ndarray, shape (3,)
    """
    arr = np.asarray(v, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InvalidParameterError(
            f"{name} must be 3 finite numbers, got {np.asarray(v).tolist()}",
            [{"field": name, "value": np.asarray(v).tolist()}],
        )
    norm = float(np.linalg.norm(arr))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise InvalidParameterError(
            f"{name} must be a unit vector, got {arr.tolist()} with norm {norm:.6g}",
            [{"field": name, "value": arr.tolist(), "norm": norm}],
        )
    return arr / norm


@dataclass(frozen=True, eq=False)
class Gun:
    """A percussive rivet gun and the damping it is analysed with.

    force_n : float, [N] -- peak force F0 of each half-sine blow
    direction : ndarray, shape (3,), or None -- unit push direction in the base frame; None
        means the hole's normal where it has one, else (1, 0, 0)
    frequency_hz : float, [Hz] -- blow rate f
    blows : int -- blows per rivet N
    pulse_width_s : float, [s] -- half-sine width w, below one blow period
    damping_ratio : float -- modal damping zeta in [0, 1), 0 the paper's undamped case
    """

    force_n: float = 1300.0
    direction: np.ndarray | None = None
    frequency_hz: float = 30.0
    blows: int = 20
    pulse_width_s: float = 0.002
    damping_ratio: float = 0.02

    def __post_init__(self):
        def bad(name, value, rule):
            raise InvalidParameterError(
                f"gun.{name} must be {rule}, got {value!r}",
                [{"field": f"gun.{name}", "value": value}],
            )

        for name in ("force_n", "frequency_hz", "pulse_width_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                bad(name, value, "a finite number > 0")
            object.__setattr__(self, name, float(value))
        if isinstance(self.blows, bool) or not isinstance(self.blows, int | np.integer):
            bad("blows", self.blows, "an integer >= 1")
        if not 1 <= int(self.blows) <= 10_000:
            bad("blows", self.blows, "an integer in [1, 10000]")
        object.__setattr__(self, "blows", int(self.blows))
        if self.pulse_width_s >= 1.0 / self.frequency_hz:
            bad(
                "pulse_width_s",
                self.pulse_width_s,
                f"shorter than one blow period (1/frequency_hz = {1 / self.frequency_hz:g} s)",
            )
        z = self.damping_ratio
        if not (isinstance(z, int | float) and math.isfinite(z) and 0 <= z < 1):
            bad("damping_ratio", z, "in [0, 1)")
        object.__setattr__(self, "damping_ratio", float(z))
        if self.direction is not None:
            d = unit_vector(self.direction, "gun.direction")
            d.setflags(write=False)
            object.__setattr__(self, "direction", d)

    @property
    def period_s(self) -> float:
        """Time between blows, [s]."""
        return 1.0 / self.frequency_hz

    @property
    def duration_s(self) -> float:
        """The response window [0, N/f], [s]: the riveting dwell at a hole."""
        return self.blows / self.frequency_hz

    def push_direction(self, normal=None) -> np.ndarray:
        """The unit push direction, shape (3,): own direction, else `normal`, else (1, 0, 0)."""
        if self.direction is not None:
            return np.array(self.direction)
        if normal is not None:
            return unit_vector(normal, "normal")
        return np.array([1.0, 0.0, 0.0])

    def force(self, t) -> np.ndarray:
        """F(t), shape of t, [N], for t [s]; zero outside the blows."""
        t = np.asarray(t, dtype=float)
        n = np.floor(t * self.frequency_hz)
        tau = t - n / self.frequency_hz
        on = (n >= 0) & (n < self.blows) & (tau < self.pulse_width_s)
        return np.where(on, self.force_n * np.sin(math.pi * tau / self.pulse_width_s), 0.0)

    def to_dict(self) -> dict:
        return {
            "force_n": self.force_n,
            "direction": None if self.direction is None else self.direction.tolist(),
            "frequency_hz": self.frequency_hz,
            "blows": self.blows,
            "pulse_width_s": self.pulse_width_s,
            "damping_ratio": self.damping_ratio,
        }

    def same_as(self, other: Gun) -> bool:
        return self.to_dict() == other.to_dict()
