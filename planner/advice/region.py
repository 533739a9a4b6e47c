"""The search region of a placement: ranges of the panel frame's translation and yaw.

A candidate frame keeps the pattern's roll and pitch and takes its translation (x, y, z) [m]
and yaw [rad] from a regular grid over the region: `counts[k]` values from `low[k]` to
`high[k]` inclusive (one value, `low[k]`, when counts[k] == 1 and the range is a point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import InvalidParameterError, TooLargeError

AXES = ("x", "y", "z", "yaw")
# Defaults: the arm's front reach (outer reach a2 + a3 = 1 m from the shoulder) for the panel
# frame's origin, and +-30 deg of yaw about the pattern's own.
DEFAULT_LOW = (0.4, -0.4, -0.4, -math.radians(30.0))
DEFAULT_HIGH = (1.0, 0.4, 0.4, math.radians(30.0))
DEFAULT_COUNTS = (9, 9, 9, 3)  # 2187 candidates
MAX_OFFSET_M = 3.0  # [m] a translation bound farther than this from the base is "huge"
MAX_YAW_SPAN = 2.0 * math.pi  # [rad] a yaw range wider than a turn is "huge"


class RegionError(InvalidParameterError):
    """A search region that is empty, inverted or huge; details name the axis and values."""

    code = "invalid_request"


@dataclass(frozen=True)
class SearchRegion:
    """Ranges of the candidate panel frames.

    low, high : tuple of 4 float -- x, y, z [m] of the frame's translation (base frame) and
        its yaw [rad] (rpy[2]); low <= high
    counts : tuple of 4 int -- grid values per axis, >= 1 (1: low alone)
    """

    low: tuple[float, float, float, float] = DEFAULT_LOW
    high: tuple[float, float, float, float] = DEFAULT_HIGH
    counts: tuple[int, int, int, int] = DEFAULT_COUNTS

    def __post_init__(self):
        low, high, counts = (tuple(v) for v in (self.low, self.high, self.counts))
        if not (len(low) == len(high) == len(counts) == 4):
            raise RegionError(
                "region needs 4 axes (x, y, z, yaw) in low, high and counts, got "
                f"{len(low)}, {len(high)}, {len(counts)}",
                [{"field": "region", "low": list(low), "high": list(high),
                  "counts": list(counts)}])
        for k, axis in enumerate(AXES):
            lo, hi, n = low[k], high[k], counts[k]
            where = {"field": f"region.{axis}", "low": lo, "high": hi, "count": n}
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise RegionError(f"region {axis} bounds must be finite, got [{lo}, {hi}]",
                                  [where])
            if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
                raise RegionError(f"region {axis} is empty: count must be an integer >= 1, "
                                  f"got {n!r}", [where])
            if lo > hi:
                raise RegionError(f"region {axis} is inverted: low {lo:g} > high {hi:g}",
                                  [where])
            if n > 1 and lo == hi:
                raise RegionError(f"region {axis} is empty: {n} values asked of the point "
                                  f"range [{lo:g}, {hi:g}]", [where])
            if axis == "yaw":
                if hi - lo > MAX_YAW_SPAN:
                    raise RegionError(f"region yaw is huge: span {hi - lo:g} rad is more than "
                                      f"one turn ({MAX_YAW_SPAN:g} rad)", [where])
            elif max(abs(lo), abs(hi)) > MAX_OFFSET_M:
                raise RegionError(f"region {axis} is huge: [{lo:g}, {hi:g}] m reaches beyond "
                                  f"{MAX_OFFSET_M:g} m of the base (the arm reaches 1 m)",
                                  [where])
        object.__setattr__(self, "low", tuple(float(v) for v in low))
        object.__setattr__(self, "high", tuple(float(v) for v in high))
        object.__setattr__(self, "counts", tuple(int(v) for v in counts))

    @classmethod
    def from_steps(cls, low, high, steps) -> SearchRegion:
        """The region whose axis k runs from low[k] in steps of steps[k] up to high[k].

        steps : 4 float, [m, m, m, rad], each > 0 (a point range takes one value)
        """
        bounds = cls(tuple(low), tuple(high), (1, 1, 1, 1))  # the bounds' checks first
        counts, top = [], []
        for k, axis in enumerate(AXES):
            s = float(steps[k])
            if not (math.isfinite(s) and s > 0):
                raise RegionError(f"region {axis} step must be finite and > 0, got {s!r}",
                                  [{"field": f"region.{axis}", "step": s}])
            n = int(math.floor((bounds.high[k] - bounds.low[k]) / s + 1e-9)) + 1
            counts.append(n)
            top.append(bounds.low[k] + (n - 1) * s)
        return cls(bounds.low, tuple(top), tuple(counts))

    @property
    def n_candidates(self) -> int:
        return int(np.prod(self.counts))

    def axis_values(self, k: int) -> np.ndarray:
        """Grid values of axis k, shape (counts[k],), [m] or [rad]."""
        return np.linspace(self.low[k], self.high[k], self.counts[k])

    def grid(self) -> np.ndarray:
        """Every candidate (x, y, z, yaw), shape (n_candidates, 4), C order over (x, y, z, yaw)."""
        axes = [self.axis_values(k) for k in range(4)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)

    def check_size(self, max_candidates: int) -> None:
        """TooLargeError (413) when the region holds more than `max_candidates` frames."""
        n = self.n_candidates
        if n > max_candidates:
            raise TooLargeError(
                f"the region holds {n} candidate frames ({' x '.join(map(str, self.counts))}); "
                f"the limit is {max_candidates}",
                [{"field": "region.counts", "counts": list(self.counts), "n_candidates": n,
                  "max_candidates": max_candidates}])

    def to_dict(self) -> dict:
        return {"low": list(self.low), "high": list(self.high), "counts": list(self.counts)}
