"""Resonance margin: how far a blow train's rate and its harmonics sit from the arm's modes.

A train of blows at rate f drives the arm at f and at every harmonic k f (k = 1, 2, ...; the
2 ms half-sine pulses carry harmonics far above the top mode). For a hole whose chosen
configuration has natural frequencies f_1 < f_2 < f_3, the harmonic nearest mode i is
k_i = max(1, round(f_i / f)), and the resonance margin is

    margin = min_i |k_i f - f_i| / f_i        (dimensionless; 0 is resonance).

Only harmonics near a mode matter: the nearest one to each mode is below the top mode or the
first one above it, so this is the distance of "the rate and its harmonics below the top mode"
(and the one just above it) from the nearest natural frequency, relative to that frequency.
A plan's summary warns for every hole whose margin is below MARGIN_WARNING (5 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MARGIN_WARNING = 0.05
LISTED = 10  # holes named in the warning


@dataclass(frozen=True)
class ResonanceMargin:
    """Margins of n holes at one blow rate.

    margin : ndarray, shape (n,) -- min_i |k_i f - f_i| / f_i, dimensionless
    mode : ndarray, shape (n,), int -- the nearest mode (0, 1, 2)
    harmonic : ndarray, shape (n,), int -- k >= 1 of the harmonic nearest that mode
    frequency_hz : ndarray, shape (n,), [Hz] -- that mode's natural frequency
    """

    margin: np.ndarray
    mode: np.ndarray
    harmonic: np.ndarray
    frequency_hz: np.ndarray


def resonance_margin(natural_frequencies_hz, blow_rate_hz) -> ResonanceMargin:
    """Resonance margin of each hole (batched over holes, and over rates by broadcasting).

    natural_frequencies_hz : ndarray, shape (..., 3), [Hz], > 0
    blow_rate_hz : float or ndarray broadcastable to shape (...), [Hz], > 0
    -> ResonanceMargin with arrays of shape (...)
    """
    fn = np.asarray(natural_frequencies_hz, dtype=float)
    f = np.asarray(blow_rate_hz, dtype=float)[..., None]
    k = np.maximum(np.rint(fn / f), 1.0)
    rel = np.abs(k * f - fn) / fn  # (..., 3)
    mode = np.argmin(rel, axis=-1)
    pick = lambda a: np.take_along_axis(np.broadcast_to(a, rel.shape), mode[..., None], -1)[..., 0]  # noqa: E731
    return ResonanceMargin(pick(rel), mode, pick(k).astype(int), pick(fn))


def resonance_warnings(ids, natural_frequencies_hz, blow_rate_hz: float,
                       threshold: float = MARGIN_WARNING) -> tuple[str, ...]:
    """The plan summary's warnings: one line for the holes whose margin is below `threshold`.

    ids : sequence of str, length n; natural_frequencies_hz : ndarray, shape (n, 3), [Hz]
    -> () when every hole keeps its margin
    """
    ids = list(ids)
    if not ids:
        return ()
    m = resonance_margin(np.asarray(natural_frequencies_hz, dtype=float), blow_rate_hz)
    low = np.flatnonzero(m.margin < threshold)
    if low.size == 0:
        return ()
    low = low[np.argsort(m.margin[low], kind="stable")]
    named = "; ".join(
        f"{ids[i]} {100 * m.margin[i]:.1f} % ({m.harmonic[i]} x {blow_rate_hz:g} Hz = "
        f"{m.harmonic[i] * blow_rate_hz:.1f} Hz against mode {m.mode[i] + 1} at "
        f"{m.frequency_hz[i]:.1f} Hz)" for i in low[:LISTED])
    more = f"; and {low.size - LISTED} more" if low.size > LISTED else ""
    return (f"resonance: {low.size} of {len(ids)} holes have a resonance margin below "
            f"{100 * threshold:g} % at the blow rate {blow_rate_hz:g} Hz: {named}{more} "
            "(see POST /v1/advice/blow-rate)",)
