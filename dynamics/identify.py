"""Calibration: the joint stiffnesses, the modal damping and (optionally) a tool mass at the tip
that together explain the modes of every ring-down record across its poses.

The damping law is MODEL.md's: one modal damping ratio zeta on every mode. The fit is a bounded
least-squares problem (scipy.optimize.least_squares, 'trf') over
    theta = (ln K1, ln K2, ln K3, zeta[, m_tool])
whose residuals are, for every mode of every record, (f_model - f_fit) / sigma_f and
(zeta - zeta_fit) / sigma_zeta, with the record fit's own uncertainties (floored, so that no
single mode dominates). The model's modes are those of the base robot with the candidate
stiffness, and the tool mass folded into link 3 as a point mass at the tool point. Fitted modes
are matched to the model's by order when a record shows all three, else to the nearest model
mode (re-matched once at the solution).

The covariance is s^2 (J^T J)^-1 at the solution (s^2 the reduced chi-square); the 95 %
intervals are 1.96 sigma. When the column-scaled Jacobian is ill-conditioned (the poses cannot
separate the parameters) the result carries a rank-deficiency warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from itertools import product

import numpy as np
from scipy.optimize import least_squares

from dynamics.errors import InvalidParameterError
from dynamics.modal import modal_analysis
from dynamics.modal_fit import ModalFit, fit_record
from dynamics.ring_down import RingDownRecord
from dynamics.robot import RobotModel

Z95 = 1.959963984540054
RANK_COND_LIMIT = 1e6  # condition number of the column-scaled Jacobian beyond which we warn
REL_SIGMA_FLOOR_F = 2e-4  # a fitted frequency is trusted to no better than 0.02 %
SIGMA_FLOOR_ZETA = 5e-4
STIFFNESS_BOUNDS = (0.2, 5.0)  # times the base robot's
TOOL_MASS_MAX_KG = 50.0
MATCH_LIMIT = 1.2  # a fitted mode more than 20 % from every model mode is left out
ROBUST_SCALE = 3.0  # residuals (in sigma) beyond which the soft-L1 loss discounts them


class CalibrationError(InvalidParameterError):
    """The records cannot calibrate the arm (too few modes)."""


def with_tool_mass(robot: RobotModel, mass_kg: float) -> RobotModel:
    """`robot` with a point mass [kg] at the tool point, folded into link 3 (mass, centroid,
    inertia about the new centroid by the parallel-axis theorem)."""
    if mass_kg == 0:
        return robot
    m3, a3 = float(robot.masses[2]), float(robot.lengths[2])
    c3 = np.array(robot.com[2])
    tip = np.array([a3, 0.0, 0.0])
    total = m3 + mass_kg
    c_new = (m3 * c3 + mass_kg * tip) / total

    def shift(d):
        return float(d @ d) * np.eye(3) - np.outer(d, d)

    inertia3 = robot.inertia[2] + m3 * shift(c3 - c_new) + mass_kg * shift(tip - c_new)
    masses = np.array(robot.masses)
    masses[2] = total
    com = np.array(robot.com)
    com[2] = c_new
    inertia = np.array(robot.inertia)
    inertia[2] = inertia3
    return replace(robot, masses=masses, com=com, inertia=inertia)


@dataclass(frozen=True)
class RecordResidual:
    """How well the calibrated model explains one record.

    record : str
    matched : ndarray, shape (p,), int -- the model mode of each fitted mode (-1: none)
    model_frequencies_hz : ndarray, shape (3,), [Hz] -- the calibrated model's, at its pose
    frequency_error_rel : ndarray, shape (p,) -- (model - fitted) / fitted
    damping_error : ndarray, shape (p,) -- zeta - fitted zeta
    rms_normalised : float -- RMS of the record's residuals in units of their sigma
    """

    record: str
    matched: np.ndarray
    model_frequencies_hz: np.ndarray
    frequency_error_rel: np.ndarray
    damping_error: np.ndarray
    rms_normalised: float

    def to_dict(self) -> dict:
        return {"record": self.record, "matched_mode": self.matched.tolist(),
                "model_frequencies_hz": self.model_frequencies_hz.tolist(),
                "frequency_error_rel": self.frequency_error_rel.tolist(),
                "damping_error": self.damping_error.tolist(),
                "rms_normalised": self.rms_normalised}


@dataclass(frozen=True)
class Band:
    """The identified parameters' 95 % band: what the plan's `robust` option should cover.

    stiffness_rel : ndarray, shape (3,) -- +- relative half-width per joint (0.01 = 1 %)
    damping_ratio : tuple (low, high)
    """

    stiffness_rel: np.ndarray
    damping_ratio: tuple[float, float]

    def to_dict(self) -> dict:
        return {"stiffness_rel": self.stiffness_rel.tolist(),
                "stiffness_pct": (100 * self.stiffness_rel).tolist(),
                "damping_ratio": list(self.damping_ratio)}


@dataclass(frozen=True)
class Calibration:
    """The calibrated arm and how well the records determine it.

    robot : RobotModel -- the base robot with the identified stiffness (and tool mass)
    stiffness : ndarray, shape (3,), [N m/rad]; stiffness_ci95 : ndarray, shape (3, 2)
    damping_ratio : float; damping_ci95 : tuple (low, high)
    tool_mass_kg : float or None (None: not fitted); tool_mass_ci95 : tuple or None
    covariance : ndarray, shape (k, k) -- of theta = (ln K, zeta[, m_tool])
    condition_number : float -- of the column-scaled Jacobian
    fits : tuple of ModalFit; residuals : tuple of RecordResidual
    warnings : tuple of str
    """

    robot: RobotModel
    stiffness: np.ndarray
    stiffness_ci95: np.ndarray
    damping_ratio: float
    damping_ci95: tuple[float, float]
    tool_mass_kg: float | None
    tool_mass_ci95: tuple[float, float] | None
    covariance: np.ndarray
    condition_number: float
    chi2_reduced: float
    fits: tuple[ModalFit, ...]
    residuals: tuple[RecordResidual, ...]
    warnings: tuple[str, ...] = field(default=())

    @property
    def band(self) -> Band:
        """The 95 % band (stiffness +- % per joint, zeta range) for the plan's `robust` option."""
        half = Z95 * np.sqrt(np.diag(self.covariance)[:3])
        return Band(stiffness_rel=np.expm1(half), damping_ratio=self.damping_ci95)

    def to_dict(self) -> dict:
        return {
            "stiffness_nm_per_rad": self.stiffness.tolist(),
            "stiffness_ci95_nm_per_rad": self.stiffness_ci95.tolist(),
            "damping_ratio": self.damping_ratio,
            "damping_ratio_ci95": list(self.damping_ci95),
            "tool_mass_kg": self.tool_mass_kg,
            "tool_mass_ci95_kg": None if self.tool_mass_ci95 is None else list(self.tool_mass_ci95),
            "band": self.band.to_dict(),
            "condition_number": self.condition_number,
            "chi2_reduced": self.chi2_reduced,
            "warnings": list(self.warnings),
            "records": [
                {**f.to_dict(), **r.to_dict()}
                for f, r in zip(self.fits, self.residuals, strict=True)
            ],
        }


def _match(fitted: np.ndarray, model: np.ndarray) -> np.ndarray:
    """The model mode (index into model (3,)) of each fitted frequency (p,), or -1 for none:
    the one-to-one assignment of least squared log-ratio, where leaving a mode unmatched costs
    as much as a MATCH_LIMIT ratio (a spurious or misidentified mode explains nothing)."""
    limit = math.log(MATCH_LIMIT) ** 2
    best, best_cost = None, math.inf
    for combo in product(range(-1, model.size), repeat=fitted.size):
        used = [c for c in combo if c >= 0]
        if len(set(used)) != len(used):
            continue
        cost = sum(limit if c < 0 else min(limit, float(np.log(f / model[c]) ** 2)) + 1e-12
                   for f, c in zip(fitted, combo, strict=True))
        if cost < best_cost:
            best, best_cost = combo, cost
    out = np.array(best, dtype=int)
    for i, c in enumerate(out):  # a match beyond the limit is no match
        if c >= 0 and np.log(fitted[i] / model[c]) ** 2 >= limit:
            out[i] = -1
    return out


class _Problem:
    def __init__(self, base: RobotModel, fits, poses, fit_tool_mass: bool):
        self.base = base
        self.fits = fits
        self.poses = poses
        self.fit_tool_mass = fit_tool_mass
        self.k0 = np.array(base.stiffness)
        self.matches: list[np.ndarray] = []

    def robot(self, x) -> RobotModel:
        r = replace(self.base, stiffness=np.exp(x[:3]))
        return with_tool_mass(r, float(x[4])) if self.fit_tool_mass else r

    def frequencies(self, x) -> np.ndarray:
        return modal_analysis(self.robot(x), self.poses).frequencies_hz  # (n, 3)

    def rematch(self, x) -> bool:
        freqs = self.frequencies(x)
        new = [_match(f.frequencies_hz, freqs[i]) for i, f in enumerate(self.fits)]
        changed = len(new) != len(self.matches) or any(
            not np.array_equal(a, b) for a, b in zip(new, self.matches, strict=False))
        self.matches = new
        return changed

    def parts(self, x) -> list[np.ndarray]:
        freqs = self.frequencies(x)
        out = []
        for i, f in enumerate(self.fits):
            m = self.matches[i]
            on = m >= 0
            fm = freqs[i, m[on]]
            sf = np.hypot(f.frequency_sigma_hz[on], REL_SIGMA_FLOOR_F * f.frequencies_hz[on])
            sz = np.hypot(f.damping_sigma[on], SIGMA_FLOOR_ZETA)
            out.append(np.concatenate([(fm - f.frequencies_hz[on]) / sf,
                                       (x[3] - f.damping_ratios[on]) / sz]))
        return out

    def residual(self, x) -> np.ndarray:
        return np.concatenate(self.parts(x))


def calibrate(records: list[RingDownRecord] | tuple[RingDownRecord, ...], base: RobotModel,
              fit_tool_mass: bool = False, fits: tuple[ModalFit, ...] | None = None,
              zeta0: float = 0.02) -> Calibration:
    """Identify the arm from ring-down records (each fitted with `fit_record` unless `fits`
    are given). `base` gives everything but the stiffness (its stiffness starts the search)."""
    if not records:
        raise CalibrationError("calibration needs at least one record", [{"field": "records"}])
    fits = tuple(fits) if fits is not None else tuple(fit_record(r) for r in records)
    poses = np.array([r.q for r in records])
    n_modes = sum(f.n_modes for f in fits)
    n_par = 5 if fit_tool_mass else 4
    if n_modes < 4:
        raise CalibrationError(
            f"the records show {n_modes} modes in all; at least 4 are needed for three "
            "stiffnesses and a damping ratio", [{"field": "records", "modes": n_modes}])
    prob = _Problem(base, fits, poses, fit_tool_mass)
    x0 = np.concatenate([np.log(prob.k0), [zeta0]] + ([[0.5]] if fit_tool_mass else []))
    lo = np.concatenate([np.log(prob.k0 * STIFFNESS_BOUNDS[0]), [0.0]]
                        + ([[0.0]] if fit_tool_mass else []))
    hi = np.concatenate([np.log(prob.k0 * STIFFNESS_BOUNDS[1]), [0.5]]
                        + ([[TOOL_MASS_MAX_KG]] if fit_tool_mass else []))
    prob.rematch(x0)
    sol = None
    for _ in range(3):
        sol = least_squares(prob.residual, x0, bounds=(lo, hi), method="trf",
                            loss="soft_l1", f_scale=ROBUST_SCALE,
                            x_scale=np.concatenate([[0.01] * 3, [1e-3]]
                                                   + ([[0.1]] if fit_tool_mass else [])),
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
        x0 = sol.x
        if not prob.rematch(sol.x):
            break
    x = sol.x
    r = prob.residual(x)
    n_modes = int(sum(np.sum(m >= 0) for m in prob.matches))
    dof = max(r.size - n_par, 1)
    chi2 = float(r @ r) / dof
    jac = sol.jac
    colnorm = np.linalg.norm(jac, axis=0)
    colnorm[colnorm == 0] = 1.0
    sv = np.linalg.svd(jac / colnorm, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    cov = np.linalg.pinv(jac.T @ jac) * max(chi2, 1e-12)
    sig = np.sqrt(np.maximum(np.diag(cov), 0))
    warnings = []
    if not math.isfinite(cond) or cond > RANK_COND_LIMIT or n_modes < n_par + 2:
        warnings.append(
            f"rank-deficient: the poses cannot separate the parameters (condition number "
            f"{cond:.3g} over {n_modes} modes); record more poses that move the modes apart")
    names = ["K1", "K2", "K3", "zeta", "tool_mass"][:n_par]
    weak = [n for n, s, v in zip(names, sig, x, strict=True)
            if (n.startswith("K") and s > 0.05) or (n == "zeta" and s > 0.25 * max(v, 1e-6))]
    if weak:
        warnings.append(f"poorly determined: {', '.join(weak)} (95 % interval above +-10 % "
                        "for a stiffness or +-50 % for the damping)")
    at_bound = [n for n, v, a, b in zip(names, x, lo, hi, strict=True)
                if abs(v - a) < 1e-9 or abs(v - b) < 1e-9]
    if at_bound:
        warnings.append(f"at a bound: {', '.join(at_bound)}")
    k = np.exp(x[:3])
    k_ci = np.stack([np.exp(x[:3] - Z95 * sig[:3]), np.exp(x[:3] + Z95 * sig[:3])], axis=1)
    zeta = float(x[3])
    z_ci = (max(0.0, zeta - Z95 * sig[3]), zeta + Z95 * sig[3])
    tool = float(x[4]) if fit_tool_mass else None
    tool_ci = (max(0.0, tool - Z95 * sig[4]), tool + Z95 * sig[4]) if fit_tool_mass else None
    robot = prob.robot(x)
    robot = replace(robot, name=f"{base.name}_calibrated" if not base.name.endswith(
        "_calibrated") else base.name)
    freqs = prob.frequencies(x)
    residuals = []
    for i, (f, part) in enumerate(zip(fits, prob.parts(x), strict=True)):
        m = prob.matches[i]
        fm = np.where(m >= 0, freqs[i, np.maximum(m, 0)], np.nan)
        residuals.append(RecordResidual(
            record=f.record, matched=m, model_frequencies_hz=freqs[i],
            frequency_error_rel=(fm - f.frequencies_hz) / f.frequencies_hz,
            damping_error=np.where(m >= 0, zeta - f.damping_ratios, np.nan),
            rms_normalised=float(np.sqrt(np.mean(part**2))) if part.size else math.nan))
    unmatched = [f"{f.record} at {f.frequencies_hz[j]:.2f} Hz" for f, r in zip(fits, residuals,
                 strict=True) for j in np.flatnonzero(r.matched < 0)]
    if unmatched:
        warnings.append(f"modes no model mode explains (left out): {', '.join(unmatched)}")
    outliers = [r.record for r in residuals if r.rms_normalised > 5 * max(1.0, math.sqrt(chi2))]
    if outliers:
        warnings.append(f"records the model explains poorly (residual above 5 sigma): "
                        f"{', '.join(outliers)}")
    return Calibration(robot=robot, stiffness=k, stiffness_ci95=k_ci, damping_ratio=zeta,
                       damping_ci95=z_ci, tool_mass_kg=tool, tool_mass_ci95=tool_ci,
                       covariance=cov, condition_number=cond, chi2_reduced=chi2, fits=fits,
                       residuals=tuple(residuals), warnings=tuple(warnings))
