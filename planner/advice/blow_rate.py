"""What blow rate keeps the arm clear of resonance: the peak response against the gun's rate.

Each hole is riveted in the configuration its verdict chooses at the requested rate
(planner.suitability.assess_holes: the branch of least vibration, the exact response); the
branch stays fixed over the sweep, as the panel and the arm do. For every rate of the sweep
the exact response (dynamics.response.impact_response) of one rivet's blow train -- the same
blows, force, pulse and damping, only the rate changed -- gives each hole's peak tip deflection
over its window [0, N/f]; the pattern's worst peak is their maximum. The rate that minimises
the pattern's worst peak is the best point of the sweep, refined by a bounded scalar search
between its two neighbours (scipy.optimize.minimize_scalar); the gain is measured against the
exact worst peak at the requested rate. Where the worst peak is flat in the rate (the first
blow's own peak, before any build-up, rules it) the rate nearest the requested one is taken
among the tied ones. Per hole the resonance margin (planner.resonance) is
given at the requested and at the best rate.

The adjustable range defaults to 20-40 Hz: an assumption (MODEL.md gives the gun's 30 Hz, not
its range); a request sets its own.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize_scalar

from dynamics.response import impact_response
from dynamics.robot import RobotModel
from planner.errors import InvalidParameterError, TooLargeError, UnreachableError
from planner.pattern import HolePattern
from planner.resonance import MARGIN_WARNING, resonance_margin
from planner.suitability import Thresholds, assess_holes

logger = logging.getLogger(__name__)

DEFAULT_RANGE_HZ = (20.0, 40.0)  # an assumption: the gun's adjustable range is not in MODEL.md
DEFAULT_RATES = 81
MAX_RATES = 401
REFINE_XATOL_HZ = 1e-3
MAX_SWEEP_BLOWS = 2_000_000  # holes x rates x blows per sweep (a 243-hole default: 394k)
TIE_RTOL = 1e-9  # rates whose worst peaks are this close tie; the nearest to the requested wins


@dataclass(frozen=True)
class RateSweep:
    """The rates to sweep: `n_rates` evenly from `low_hz` to `high_hz` inclusive, [Hz]."""

    low_hz: float = DEFAULT_RANGE_HZ[0]
    high_hz: float = DEFAULT_RANGE_HZ[1]
    n_rates: int = DEFAULT_RATES

    def check(self, pulse_width_s: float) -> None:
        """InvalidParameterError (422) for an empty, inverted or impossible range."""
        lo, hi, n = self.low_hz, self.high_hz, self.n_rates
        where = [{"field": "rates", "low_hz": lo, "high_hz": hi, "n_rates": n}]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo > 0):
            raise InvalidParameterError(f"the rate range must be finite and > 0, got "
                                        f"[{lo}, {hi}] Hz", where)
        if lo >= hi:
            raise InvalidParameterError(f"the rate range is {'empty' if lo == hi else 'inverted'}"
                                        f": low {lo:g} Hz >= high {hi:g} Hz", where)
        if isinstance(n, bool) or not isinstance(n, int) or not 3 <= n <= MAX_RATES:
            raise InvalidParameterError(f"n_rates must be an integer in [3, {MAX_RATES}], got "
                                        f"{n!r}", where)
        if hi >= 1.0 / pulse_width_s:
            raise InvalidParameterError(
                f"the rate range reaches {hi:g} Hz: a {pulse_width_s:g} s pulse needs a rate "
                f"below {1.0 / pulse_width_s:g} Hz", where)

    def rates(self) -> np.ndarray:
        """Shape (n_rates,), [Hz]."""
        return np.linspace(self.low_hz, self.high_hz, self.n_rates)

    def to_dict(self) -> dict:
        return {"low_hz": self.low_hz, "high_hz": self.high_hz, "n_rates": self.n_rates}


@dataclass(frozen=True, eq=False)
class BlowRateAdvice:
    """The sweep and its verdict.

    rates_hz : ndarray, shape (r,), [Hz]; peaks_m : ndarray, shape (r, h), [m] -- peak tip
        deflection of each reachable hole at each rate; worst_m : ndarray, shape (r,), [m]
    hole_ids : tuple of str, length h (reachable holes, pattern order); unreachable : tuple
    natural_frequencies_hz : ndarray, shape (h, 3), [Hz]; branches : tuple of str
    requested_hz : float; requested_worst_m : float, [m] -- exact, at the requested rate
    requested_peaks_m : ndarray, shape (h,), [m]
    best_hz : float; best_worst_m : float, [m]; best_peaks_m : ndarray, shape (h,), [m]
    gain_m : float, [m] = requested_worst_m - best_worst_m; gain_ratio = gain / requested
    margin_requested, margin_best : planner.resonance.ResonanceMargin over the h holes
    worst_holes : tuple of int -- columns of `peaks_m`, worst at the requested rate first
    """

    sweep: RateSweep
    rates_hz: np.ndarray
    peaks_m: np.ndarray
    worst_m: np.ndarray
    hole_ids: tuple[str, ...]
    unreachable: tuple[str, ...]
    branches: tuple[str, ...]
    natural_frequencies_hz: np.ndarray
    requested_hz: float
    requested_worst_m: float
    requested_peaks_m: np.ndarray
    best_hz: float
    best_worst_m: float
    best_peaks_m: np.ndarray
    gain_m: float
    gain_ratio: float
    margin_requested: object
    margin_best: object
    worst_holes: tuple[int, ...]
    margin_warning: float
    wall_time_s: float


def _peaks(robot, q, e, gun, rate_hz: float) -> np.ndarray:
    return impact_response(robot, q, replace(gun, frequency_hz=float(rate_hz)), e
                           ).peak_tip_deflection


def advise_blow_rate(robot: RobotModel, pattern: HolePattern, sweep: RateSweep | None = None,
                     vmap=None, thresholds: Thresholds | None = None,
                     n_worst: int = 5) -> BlowRateAdvice:
    """Sweep the blow rate for `pattern` (module docstring).

    vmap : screens the verdicts' branches, as in a plan; UnreachableError when no hole is
    reachable.
    """
    t0 = time.perf_counter()
    sweep = sweep or RateSweep()
    gun = pattern.gun
    sweep.check(gun.pulse_width_s)
    verdicts = assess_holes(robot, pattern, thresholds, vmap)
    used = [v for v in verdicts if v.reachable]
    if not used:
        raise UnreachableError(f"none of the {len(verdicts)} holes is reachable",
                               [{"id": v.id, "reason": v.reason} for v in verdicts])
    work = len(used) * sweep.n_rates * gun.blows
    if work > MAX_SWEEP_BLOWS:
        raise TooLargeError(
            f"the sweep asks {len(used)} holes x {sweep.n_rates} rates x {gun.blows} blows = "
            f"{work} blow responses; the limit is {MAX_SWEEP_BLOWS}",
            [{"field": "rates.n_rates", "n_holes": len(used), "n_rates": sweep.n_rates,
              "blows": gun.blows, "max": MAX_SWEEP_BLOWS}])
    q = np.array([v.q for v in used])
    e = np.array([v.push_direction for v in used])
    rates = sweep.rates()
    peaks = np.array([_peaks(robot, q, e, gun, f) for f in rates])  # (r, h)
    worst = peaks.max(axis=1)
    ties = np.flatnonzero(worst <= worst.min() * (1 + TIE_RTOL))  # a plateau: the first
    k = int(ties[np.argmin(np.abs(rates[ties] - gun.frequency_hz))])  # blow's peak rules
    best_hz, best_worst = float(rates[k]), float(worst[k])
    lo, hi = float(rates[max(k - 1, 0)]), float(rates[min(k + 1, rates.size - 1)])
    res = minimize_scalar(lambda f: float(_peaks(robot, q, e, gun, f).max()), bounds=(lo, hi),
                          method="bounded", options={"xatol": REFINE_XATOL_HZ})
    if res.fun < best_worst * (1 - TIE_RTOL):
        best_hz, best_worst = float(res.x), float(res.fun)
    best_peaks = _peaks(robot, q, e, gun, best_hz)
    req_peaks = np.array([v.peak_tip_deflection_m for v in used])
    req_worst = float(req_peaks.max())
    freqs = np.array([v.natural_frequencies_hz for v in used])
    gain = req_worst - best_worst
    worst_holes = tuple(int(i) for i in np.argsort(-req_peaks, kind="stable")[:n_worst])
    wall = time.perf_counter() - t0
    logger.info("blow rate: %d holes x %d rates in %.2f s; best %.3f Hz (%.4g m against %.4g m "
                "at %.3g Hz)", len(used), rates.size, wall, best_hz, best_worst, req_worst,
                gun.frequency_hz)
    return BlowRateAdvice(
        sweep=sweep, rates_hz=rates, peaks_m=peaks, worst_m=worst,
        hole_ids=tuple(v.id for v in used),
        unreachable=tuple(v.id for v in verdicts if not v.reachable),
        branches=tuple(v.branch for v in used), natural_frequencies_hz=freqs,
        requested_hz=gun.frequency_hz, requested_worst_m=req_worst, requested_peaks_m=req_peaks,
        best_hz=best_hz, best_worst_m=best_worst, best_peaks_m=best_peaks, gain_m=gain,
        gain_ratio=gain / req_worst if req_worst > 0 else 0.0,
        margin_requested=resonance_margin(freqs, gun.frequency_hz),
        margin_best=resonance_margin(freqs, best_hz), worst_holes=worst_holes,
        margin_warning=MARGIN_WARNING, wall_time_s=wall)
