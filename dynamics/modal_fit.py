"""Modal fit of one ring-down record: the frequency and damping ratio of every mode it shows,
each with its standard uncertainty.

Method (justified in README, "Identification"): a time-domain, separable nonlinear least-squares
fit (variable projection, scipy.optimize.least_squares) of the record's exact model, started
from the peaks of its spectrum (scipy.signal.periodogram, scipy.signal.find_peaks).
- blows: each mode contributes r_i g_i(t; w_i, zeta_i), g_i the exact acceleration of a unit
  modal oscillator driven by the record's (known) half-sine blow train, r_i (3,)
  a free residue vector in the sensor's axes (`train_acceleration`, the closed form of
  `BlowTrain` for one mode);
- tap: each mode contributes the free decay e^{-zeta w t} (A_i cos w_d t + B_i sin w_d t);
plus a constant per axis (the accelerometer's offset and gravity). The residues enter linearly
and are eliminated by a linear least-squares solve at every step, so the nonlinear search is over
(f_i, zeta_i) alone. The uncertainties are the diagonal of s^2 (J^T J)^-1 of that reduced
problem (Golub and Pereyra), s^2 the residual variance.

Why not sdypy-EMA (LSCF/LSFD) or pyOMA2: LSCF fits a frequency response, which needs an input
spectrum that covers the band; a 30 Hz blow train has its energy on the harmonics of 30 Hz only,
so the FRF between them is noise, and a tap has no recorded force at all. pyOMA2's
output-only methods (SSI, FDD) are built for long ambient records, not a 2 s transient whose
excitation is known. The time-domain fit uses the known excitation exactly, and neither library
is in this project's package index (README).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import find_peaks, periodogram

from dynamics.errors import InvalidParameterError
from dynamics.ring_down import RecordError, RingDownRecord

MAX_MODES = 3
F_MIN_HZ = 2.0
NYQUIST_FRACTION = 0.45
PEAK_FLOOR = 30.0  # a spectral peak must stand this far above the spectrum's median (power)
ZETA_BOUNDS = (1e-4, 0.5)
PAD = 8  # zero padding of the spectrum used for the starting guess
MERGE_REL = 0.03  # peaks closer than this (relative) are one mode


class NoModeError(RecordError):
    """A record shows no mode above its noise."""


@dataclass(frozen=True)
class ModalFit:
    """The modes one record shows.

    record : str
    frequencies_hz : ndarray, shape (p,), [Hz], ascending; frequency_sigma_hz (p,), [Hz]
    damping_ratios : ndarray, shape (p,); damping_sigma : ndarray, shape (p,)
    residues : ndarray, shape (p, 3), [m/s^2 per unit modal response] -- sensor axes
    residual_rms_m_s2 : float -- RMS of the fit's residual; signal_rms_m_s2 : float
    """

    record: str
    frequencies_hz: np.ndarray
    frequency_sigma_hz: np.ndarray
    damping_ratios: np.ndarray
    damping_sigma: np.ndarray
    residues: np.ndarray
    residual_rms_m_s2: float
    signal_rms_m_s2: float

    @property
    def n_modes(self) -> int:
        return int(self.frequencies_hz.size)

    @property
    def snr_db(self) -> float:
        """The record's signal-to-noise ratio as the fit sees it, [dB]."""
        noise = max(self.residual_rms_m_s2, 1e-300)
        return 20 * math.log10(max(self.signal_rms_m_s2, 1e-300) / noise)

    def to_dict(self) -> dict:
        return {"record": self.record, "frequencies_hz": self.frequencies_hz.tolist(),
                "frequency_sigma_hz": self.frequency_sigma_hz.tolist(),
                "damping_ratios": self.damping_ratios.tolist(),
                "damping_sigma": self.damping_sigma.tolist(),
                "residual_rms_m_s2": self.residual_rms_m_s2,
                "signal_rms_m_s2": self.signal_rms_m_s2, "snr_db": self.snr_db}


def _segment(record: RingDownRecord) -> tuple[np.ndarray, np.ndarray]:
    """Times from the excitation [s] (m,) and samples (m, 3) that the model explains."""
    t = record.t - record.excitation.time_s
    keep = t >= (0.0 if record.excitation.kind == "blows" else 1.0 / record.sample_rate_hz)
    return t[keep], record.samples[keep]


def train_acceleration(tau: np.ndarray, f_hz: float, zeta: float, gun) -> np.ndarray:
    """Acceleration of a unit-mass modal oscillator (f_hz, zeta) driven from rest by the gun's
    unit half-sine blow train, at times tau [s] from the first blow (shape (m,)), closed form.

    The same response as `BlowTrain.state` (the tests hold it to that), written for one mode
    at many times: the blows that have ended add up as a geometric series of free decays,
    the blow in progress as its forced solution, so no recursion over blows is needed.
    """
    w0 = 2 * math.pi * f_hz
    sigma, wd = zeta * w0, w0 * math.sqrt(1 - zeta * zeta)
    lam = complex(-sigma, wd)
    big, width, period, blows = math.pi / gun.pulse_width_s, gun.pulse_width_s, \
        gun.period_s, gun.blows
    den = (w0**2 - big**2) ** 2 + (2 * sigma * big) ** 2
    ap, bp = (w0**2 - big**2) / den, -2 * sigma * big / den  # x_p = ap sin + bp cos

    def amp(x0, v0):  # x(t) = Re(A e^{lam t}) for a free decay from (x0, v0)
        return complex(x0, -(v0 + sigma * x0) / wd)

    a_h = amp(-bp, -ap * big)  # the pulse's homogeneous part, from rest
    e_w = np.exp(lam * width)
    x_e = ap * math.sin(big * width) + bp * math.cos(big * width) + (a_h * e_w).real
    v_e = big * (ap * math.cos(big * width) - bp * math.sin(big * width)) + (a_h * lam * e_w).real
    a_e = amp(x_e, v_e)
    tau = np.asarray(tau, dtype=float)
    n = np.floor(tau / period)
    phase = tau - n * period
    in_pulse = (phase < width) & (n < blows) & (tau >= 0)
    ended = np.clip(n + (phase >= width), 0, blows)
    geo = (np.exp(lam * (tau - width)) - np.exp(lam * (tau - width - ended * period))) / (
        1 - np.exp(-lam * period))
    acc = (a_e * lam**2 * geo).real
    ph = np.where(in_pulse, phase, 0.0)
    forced = -big**2 * (ap * np.sin(big * ph) + bp * np.cos(big * ph)) + (
        a_h * lam**2 * np.exp(lam * ph)).real
    return np.where(tau >= 0, acc + np.where(in_pulse, forced, 0.0), 0.0)


class _Basis:
    """Columns whose span is the record's model for modes (f_hz, zeta), shape (m, k); each
    mode's column is cached, so that a finite-difference step in one mode recomputes one."""

    def __init__(self, record: RingDownRecord, tau: np.ndarray):
        self.record, self.tau = record, tau
        self.cache: dict[tuple[float, float], list[np.ndarray]] = {}

    def _mode(self, f: float, z: float) -> list[np.ndarray]:
        key = (f, z)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        tau, ex = self.tau, self.record.excitation
        w = 2 * math.pi * f
        if ex.kind == "blows":
            cols = [train_acceleration(tau, f, z, ex.gun)]
        else:
            decay = np.exp(-z * w * tau)
            wd = w * math.sqrt(1 - z * z)
            cols = [decay * np.cos(wd * tau), decay * np.sin(wd * tau)]
        if len(self.cache) > 256:
            self.cache.clear()
        self.cache[key] = cols
        return cols

    def __call__(self, f_hz, zeta) -> np.ndarray:
        cols = []
        for f, z in zip(f_hz, zeta, strict=True):
            cols += self._mode(float(f), float(z))
        cols.append(np.ones_like(self.tau))
        return np.stack(cols, axis=1)


def _project(d: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares coefficients (k, 3) of y (m, 3) on d (m, k), and the residual (m, 3)."""
    scale = np.linalg.norm(d, axis=0)
    scale[scale == 0] = 1.0
    coef, *_ = np.linalg.lstsq(d / scale, y, rcond=None)
    coef = coef / scale[:, None]
    return coef, y - d @ coef


def spectrum(x: np.ndarray, rate_hz: float, pad: int = PAD) -> tuple[np.ndarray, np.ndarray]:
    """Power spectral density summed over axes of samples x (m, 3): (f [Hz], psd [(m/s^2)^2/Hz])."""
    x = x - x.mean(axis=0)
    n = max(x.shape[0], 8) * pad
    f, p = periodogram(x, fs=rate_hz, nfft=n, axis=0, detrend=False, window="boxcar")
    return f, p.sum(axis=1)


def _peaks(x: np.ndarray, rate_hz: float, n_max: int, exclude=()) -> list[float]:
    """Up to n_max frequencies [Hz] of spectral peaks standing PEAK_FLOOR above the median."""
    if x.shape[0] < 16:
        return []
    f, p = spectrum(x, rate_hz)
    band = (f >= F_MIN_HZ) & (f <= NYQUIST_FRACTION * rate_hz)
    f, p = f[band], p[band]
    floor = float(np.median(p))
    if floor <= 0:
        return []
    idx, props = find_peaks(p, height=PEAK_FLOOR * floor, prominence=0.5 * PEAK_FLOOR * floor)
    order = idx[np.argsort(-props["prominences"])]
    chosen: list[float] = []
    for i in order:
        fi = float(f[i])
        if all(abs(fi - c) > MERGE_REL * c for c in list(chosen) + list(exclude)):
            chosen.append(fi)
        if len(chosen) == n_max:
            break
    return sorted(chosen)


@dataclass(frozen=True)
class _Solution:
    x: np.ndarray  # (f_1..p [Hz], zeta_1..p)
    cost: float
    jac: np.ndarray  # d residual / d x at x


def _solve(record, tau, y, f0, z0) -> _Solution:
    """Levenberg-Marquardt (MINPACK, via least_squares) over u = (ln f, ln zeta): positive by
    construction, and the step is relative, as the uncertainties are."""
    p = len(f0)
    z0 = np.clip(z0, ZETA_BOUNDS[0], ZETA_BOUNDS[1])
    u0 = np.log(np.concatenate([f0, z0]))
    basis = _Basis(record, tau)

    def resid(u):
        x = np.exp(u)
        x[p:] = np.minimum(x[p:], 0.99)
        _, r = _project(basis(x[:p], x[p:]), y)
        return r.ravel()

    sol = least_squares(resid, u0, method="lm", xtol=1e-9, ftol=1e-9, max_nfev=60 * (p + 1))
    x = np.exp(sol.x)
    x[p:] = np.minimum(x[p:], 0.99)
    return _Solution(x=x, cost=float(sol.cost), jac=sol.jac / x)  # d r / d x = d r / d u / x


def fit_record(record: RingDownRecord, max_modes: int = MAX_MODES) -> ModalFit:
    """The modes (frequency, damping, their uncertainties) that `record` shows.

    Stepwise: the strongest peak of the free decay's spectrum is fitted first; then the
    strongest peak of the fit's residual (its free-decay part) is added and all modes refitted,
    while a mode is found, lowers the residual and is determined to 1 %, up to `max_modes`.
    Raises NoModeError (a RecordError naming the record) when the spectrum shows no mode.
    """
    check_fit_inputs(max_modes)
    tau, y = _segment(record)
    basis = _Basis(record, tau)
    free_mask = _free_mask(record, tau)
    if free_mask.sum() < 0.2 * record.sample_rate_hz:
        free_mask = np.ones_like(free_mask)
    rate = record.sample_rate_hz
    f0 = _peaks(y[free_mask], rate, 1)
    if not f0:
        raise NoModeError(f"record {record.name!r}: no mode found (no spectral peak stands "
                          f"{PEAK_FLOOR:g}x above the spectrum's median)",
                          [{"record": record.name, "field": "samples_m_s2"}])
    sol = _solve(record, tau, y, np.array(f0), np.full(1, 0.02))
    p = 1
    while p < max_modes:
        _, r = _project(basis(sol.x[:p], sol.x[p:]), y)
        extra = _peaks(r[free_mask], rate, 1, exclude=sol.x[:p])
        if not extra:
            break
        trial = _solve(record, tau, y, np.concatenate([sol.x[:p], extra]),
                       np.concatenate([sol.x[p:], [0.02]]))
        if not trial.cost < 0.8 * sol.cost:
            break
        fit = _result(record, tau, y, trial, p + 1)
        if np.any(fit.frequency_sigma_hz > 0.01 * fit.frequencies_hz) or np.any(
                fit.damping_ratios > ZETA_BOUNDS[1]) or np.any(
                np.diff(fit.frequencies_hz) < MERGE_REL * fit.frequencies_hz[:-1]):
            break
        sol, p = trial, p + 1
    fit = _result(record, tau, y, sol, p)
    if fit.frequency_sigma_hz[0] > 0.05 * fit.frequencies_hz[0] and p == 1:
        raise NoModeError(f"record {record.name!r}: no mode found (the only candidate fitted "
                          "with a frequency uncertainty above 5 %)",
                          [{"record": record.name, "field": "samples_m_s2"}])
    return fit


def free_decay(record: RingDownRecord) -> np.ndarray:
    """The samples after the excitation has ended, shape (m, 3) (the whole excited part when
    the free decay is shorter than 0.2 s)."""
    tau, y = _segment(record)
    mask = _free_mask(record, tau)
    return y[mask] if mask.sum() >= 0.2 * record.sample_rate_hz else y


def _free_mask(record: RingDownRecord, tau: np.ndarray) -> np.ndarray:
    ex = record.excitation
    end = ex.gun.duration_s if ex.kind == "blows" else 0.0
    return tau >= end + 2.0 / record.sample_rate_hz


def _result(record, tau, y, sol, p) -> ModalFit:
    f, z = sol.x[:p], sol.x[p:]
    coef, r = _project(_Basis(record, tau)(f, z), y)
    n_obs = r.size
    n_par = 2 * p + coef.size
    s2 = float(np.sum(r**2)) / max(n_obs - n_par, 1)
    jac = sol.jac
    try:
        cov = np.linalg.pinv(jac.T @ jac) * s2
        sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sig = np.full(2 * p, np.inf)
    order = np.argsort(f)
    per_mode = 2 if record.excitation.kind == "tap" else 1
    res = coef[: p * per_mode].reshape(p, per_mode, 3)
    res = np.linalg.norm(res, axis=1) if per_mode == 2 else res[:, 0]
    return ModalFit(
        record=record.name,
        frequencies_hz=f[order],
        frequency_sigma_hz=sig[:p][order],
        damping_ratios=z[order],
        damping_sigma=sig[p:][order],
        residues=res[order],
        residual_rms_m_s2=float(np.sqrt(np.mean(r**2))),
        signal_rms_m_s2=float(np.sqrt(np.mean((y - y.mean(axis=0)) ** 2))),
    )


def check_fit_inputs(max_modes: int) -> None:
    if not 1 <= max_modes <= MAX_MODES:
        raise InvalidParameterError(f"max_modes must be in [1, {MAX_MODES}], got {max_modes}",
                                    [{"field": "max_modes", "value": max_modes}])
