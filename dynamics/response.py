"""Forced response of the flexible joints, exact by modal superposition (Eq. 13-15).

Riveting (at a fixed pose q): M d'' + C d' + K d = -J^T e F(t) (the force on the arm is the
gun's recoil), C modal with ratio zeta. In mass-normalised modal coordinates every mode is a
unit-mass damped oscillator
    eta_i'' + 2 zeta w_i eta_i' + w_i^2 eta_i = b_i f(t),  b_i = -phi_i^T J^T e F0,
driven by the unit half-sine train f(t). Each blow adds the same single-pulse response and
between blows the oscillators ring freely, so the state before every blow follows from a
short recursion and the response at any time is closed form. Peaks are found on a grid fine
against the highest mode and then refined by Newton's method on the exact derivatives, so
they are exact to rounding (checked against RK45 in the tests and bench/response.py).

Motion (MODEL.md): M d'' + C d' + K d = -M qdd(t); `motion_response` integrates it exactly
with the modes frozen at one pose, for a piecewise-linear qdd (what a jerk-limited move is);
`dynamics.propagation` follows the modes along q(t) (the model of record).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq
from scipy.signal import lfilter

from dynamics.blow_train import BlowTrain, free_vibration  # noqa: F401 (re-exported)
from dynamics.impact import Gun
from dynamics.kinematics import _as_poses, jacobian
from dynamics.modal import Modes, generalized_modes, modal_analysis
from dynamics.peaks import train_peaks
from dynamics.rigid_body import mass_matrix
from dynamics.robot import RobotModel

CHUNK = 512  # poses per vectorised block (bounds memory at ~ CHUNK * 6 * samples floats)


@dataclass(frozen=True)
class ImpactResponse:
    """Peak response to one rivet's blow train at each of n poses.

    peak_deflection : ndarray, shape (n, 3), [rad] -- max |delta_j| over [0, N/f]
    peak_tip_deflection : ndarray, shape (n,), [m] -- max |J delta| over [0, N/f]
    natural_frequencies_hz : ndarray, shape (n, 3), [Hz]
    """

    peak_deflection: np.ndarray
    peak_tip_deflection: np.ndarray
    natural_frequencies_hz: np.ndarray


def _outputs(robot: RobotModel, q, modes: Modes, direction, force_n: float) -> np.ndarray:
    """Output matrices mapping modal coordinates to (delta_1..3, tip x, y, z): (n, 6, 3)."""
    jac = jacobian(robot, q)
    # the force on the arm's tool point is the gun's recoil -e F (MODEL.md, "The gun")
    b = -np.einsum("nji,nj->ni", jac @ modes.shapes, direction) * force_n  # -phi_i^T J^T e F0
    y_joint = modes.shapes * b[:, None, :]
    return np.concatenate([y_joint, jac @ y_joint], axis=1)


def impact_response(robot: RobotModel, q, gun: Gun | None = None, direction=None) -> ImpactResponse:
    """Peak response to one rivet's blow train, batched over poses.

    q : ndarray, shape (n, 3) or (3,), [rad]
    gun : Gun (default: MODEL.md's); its damping ratio is the modal damping
    direction : ndarray, shape (3,) or (n, 3) -- unit push direction in the base frame;
        default gun.push_direction()
    """
    gun = gun or Gun()
    q = np.atleast_2d(_as_poses(q))
    e = gun.push_direction() if direction is None else np.asarray(direction, dtype=float)
    e = np.broadcast_to(e, q.shape)
    modes = modal_analysis(robot, q)
    # Poses sorted by their top frequency share a coarse grid fitted to that frequency.
    order = np.argsort(modes.omega[:, -1], kind="stable")
    result = np.empty((q.shape[0], 4))
    for lo in range(0, q.shape[0], CHUNK):
        sl = order[lo : lo + CHUNK]
        sub = Modes(modes.omega[sl], modes.shapes[sl])
        outputs = _outputs(robot, q[sl], sub, e[sl], gun.force_n)
        result[sl] = train_peaks(sub.omega, outputs[:, None], gun)[:, 0]
    freqs = modes.frequencies_hz
    return ImpactResponse(
        peak_deflection=result[:, :3],
        peak_tip_deflection=result[:, 3],
        natural_frequencies_hz=freqs,
    )


def impact_deflection(robot: RobotModel, q, t, gun: Gun | None = None, direction=None):
    """Joint deflection delta(t) while riveting at one pose, exact.

    q : ndarray, shape (3,), [rad]; t : ndarray, shape (m,), [s] from the first blow
    -> (delta shape (m, 3) [rad], delta' shape (m, 3) [rad/s], tip shape (m, 3) [m])
    """
    gun = gun or Gun()
    q = np.atleast_2d(_as_poses(q))
    e = np.atleast_2d(gun.push_direction() if direction is None else direction)
    modes = modal_analysis(robot, q)
    train = BlowTrain(modes.omega, gun.damping_ratio, gun)
    out = _outputs(robot, q, modes, e, gun.force_n)[0]
    x, v, _ = train.state(np.asarray(t, dtype=float)[None, :])
    return x[0] @ out[:3].T, v[0] @ out[:3].T, x[0] @ out[3:].T


def impact_deflection_at(robot: RobotModel, q, gun: Gun, direction, t, idx):
    """Joint deflection while riveting at several poses, each at its own times, batched.

    q : ndarray, shape (n, 3), [rad]; direction : ndarray, shape (n, 3)
    t : ndarray, shape (c,), [s] from each pose's first blow; idx : ndarray, shape (c,), int --
    the pose of each time -> delta (c, 3) [rad]
    """
    q = np.atleast_2d(_as_poses(q))
    e = np.broadcast_to(np.asarray(direction, dtype=float), q.shape)
    modes = modal_analysis(robot, q)
    train = BlowTrain(modes.omega, gun.damping_ratio, gun)
    out = _outputs(robot, q, modes, e, gun.force_n)
    idx = np.asarray(idx, dtype=int)
    x, _, _ = train.state(np.asarray(t, dtype=float), idx)
    return np.einsum("cjp,cp->cj", out[idx, :3], x)


def impact_end_state(robot: RobotModel, q, gun: Gun, direction) -> tuple[np.ndarray, np.ndarray]:
    """Joint deflection and its rate when a rivet's response window ends, batched.

    q : ndarray, shape (n, 3), [rad]; direction : ndarray, shape (n, 3) or (3,)
    -> delta (n, 3) [rad], delta_dot (n, 3) [rad/s] at t = N/f
    """
    q = np.atleast_2d(_as_poses(q))
    e = np.broadcast_to(np.asarray(direction, dtype=float), q.shape)
    modes = modal_analysis(robot, q)
    train = BlowTrain(modes.omega, gun.damping_ratio, gun)
    out = _outputs(robot, q, modes, e, gun.force_n)
    x, v, _ = train.state(np.full((q.shape[0], 1), gun.duration_s))
    return (
        np.einsum("njp,np->nj", out[:, :3], x[:, 0]),
        np.einsum("njp,np->nj", out[:, :3], v[:, 0]),
    )


# -- motion-induced vibration ------------------------------------------------------------------


@dataclass(frozen=True)
class MotionResponse:
    """Residual vibration of a move at arrival (modes at the target pose).

    eta, eta_dot : ndarray, shape (3,) -- modal state at the end of the move
    energy : float, [J] -- residual modal energy 1/2 sum(eta'^2 + w^2 eta^2)
    tip_amplitude : float, [m] -- envelope of the free tip vibration at arrival,
        sum_i |J phi_i| a_i (an upper bound on every later tip excursion)
    tip_deflection : float, [m] -- |J Phi eta| at arrival
    omega : ndarray, shape (3,), [rad/s]; zeta : float
    mode_tip : ndarray, shape (3,), [m per unit modal amplitude] -- |J phi_i|
    amplitudes : ndarray, shape (3,) -- modal amplitudes a_i
    """

    eta: np.ndarray
    eta_dot: np.ndarray
    energy: float
    tip_amplitude: float
    tip_deflection: float
    omega: np.ndarray
    zeta: float
    mode_tip: np.ndarray
    amplitudes: np.ndarray

    def envelope(self, tau) -> np.ndarray:
        """Tip-vibration envelope tau [s] after arrival, shape of tau, [m]."""
        tau = np.asarray(tau, dtype=float)[..., None]
        return (self.mode_tip * self.amplitudes * np.exp(-self.zeta * self.omega * tau)).sum(-1)

    def settle_time(self, tolerance_m: float) -> float:
        """Time after arrival [s] until the tip envelope stays below tolerance_m (inf if never)."""
        if self.tip_amplitude <= tolerance_m:
            return 0.0
        if self.zeta == 0.0:
            return math.inf
        hi = 1e-3
        while self.envelope(hi) > tolerance_m:
            hi *= 2.0
        lo = hi / 2.0 if hi > 1e-3 else 0.0
        # the envelope is a sum of decaying exponentials: one root in the bracket
        root = brentq(lambda tau: float(self.envelope(tau)) - tolerance_m, lo, hi,
                      xtol=1e-12, rtol=1e-12)
        return float(root + 2e-12 + 1e-12 * root)  # past the root: below the tolerance


@dataclass(frozen=True)
class TargetModes:
    """Modes, mass matrix and Jacobian of a pose (a move's target, compute once per move), or
    of a stack of n poses (every leading axis below is then (n,)).

    omega : (3,) [rad/s]; shapes : (3, 3), mass-normalised columns; mass : (3, 3) [kg m^2];
    jacobian : (3, 3) [m/rad]
    """

    omega: np.ndarray
    shapes: np.ndarray
    mass: np.ndarray
    jacobian: np.ndarray

    @property
    def participation(self) -> np.ndarray:
        """Phi^T M, shape (..., 3, 3): eta = participation @ delta, and the modal forcing of a
        motion is -participation @ qdd."""
        return np.swapaxes(self.shapes, -1, -2) @ self.mass

    @property
    def mode_tip(self) -> np.ndarray:
        """|J phi_i|, shape (..., 3), [m per unit modal amplitude]."""
        return np.linalg.norm(self.jacobian @ self.shapes, axis=-2)


def target_modes(robot: RobotModel, q_target) -> TargetModes:
    """Modes, mass matrix and Jacobian at one target pose q_target, shape (3,), [rad]."""
    return target_modes_batch(robot, np.asarray(q_target, dtype=float).reshape(1, 3))[0]


def target_modes_batch(robot: RobotModel, q) -> tuple[TargetModes, ...]:
    """`target_modes` of every pose of q, shape (n, 3), [rad], in one batched pass."""
    q = np.atleast_2d(_as_poses(q))
    mass = mass_matrix(robot, q)
    modes = generalized_modes(mass, robot.stiffness)
    jac = jacobian(robot, q)
    return tuple(
        TargetModes(modes.omega[i], modes.shapes[i], mass[i], jac[i]) for i in range(q.shape[0])
    )


def _segment_terms(lam, h, u0, u1):
    """Exact integral of e^{-lam r} (u0 + (u1 - u0) r / h) over r in [0, h] (first-order hold)."""
    lh = lam * h
    small = np.abs(lh) < 1e-4
    e = np.exp(-lh)
    i0 = np.where(small, h * (1 - lh / 2 + lh**2 / 6), (1 - e) / np.where(small, 1, lam))
    i1 = np.where(
        small,
        h**2 * (0.5 - lh / 3 + lh**2 / 8),
        (1 - e * (1 + lh)) / np.where(small, 1, lam) ** 2,
    )
    return u0 * i0 + (u1 - u0) / h * i1


def motion_modal_history(tm: TargetModes, zeta: float, t, qdd):
    """Modal state (eta, eta') at every sample of a move, exact for piecewise-linear qdd.

    t : ndarray, shape (m,), [s], increasing; qdd : ndarray, shape (m, 3), [rad/s^2]
    -> eta, eta_dot : ndarray, shape (m, 3)
    """
    t = np.asarray(t, dtype=float)
    qdd = np.asarray(qdd, dtype=float)
    u = -(qdd @ tm.participation.T)  # (m, p) modal forcing
    sigma = zeta * tm.omega
    wd = tm.omega * math.sqrt(1 - zeta**2)
    lam = -sigma + 1j * wd  # eta = Im(z) / wd, eta' = Im(lam z) / wd, z' = lam z + u
    h = np.diff(t)[:, None]
    if h.size == 0:
        zero = np.zeros((t.size, 3))
        return zero, zero.copy()
    seg = np.exp(lam * h) * _segment_terms(lam, h, u[:-1], u[1:])  # (m-1, p)
    if np.allclose(h, h[0], rtol=1e-9, atol=0):
        a = np.exp(lam * h[0, 0])
        z = np.stack(
            [lfilter([1.0], [1.0, -a[i]], np.concatenate([[0], seg[:, i]])) for i in range(3)],
            axis=1,
        )
    else:
        z = np.zeros((t.size, 3), dtype=complex)
        step = np.exp(lam * h)
        for k in range(t.size - 1):
            z[k + 1] = step[k] * z[k] + seg[k]
    return z.imag / wd, (lam * z).imag / wd


def motion_response(tm: TargetModes, zeta: float, t, qdd) -> MotionResponse:
    """Residual vibration at the end of a move sampled at t with accelerations qdd.

    t : ndarray, shape (m,), [s]; qdd : ndarray, shape (m, 3), [rad/s^2], piecewise linear
    between samples (exact then; jerk-limited moves are).
    """
    t = np.asarray(t, dtype=float)
    qdd = np.asarray(qdd, dtype=float)
    u = -(qdd @ tm.participation.T)
    sigma = zeta * tm.omega
    wd = tm.omega * math.sqrt(1 - zeta**2)
    lam = -sigma + 1j * wd
    if t.size < 2:
        z = np.zeros(3, dtype=complex)
    else:
        h = np.diff(t)[:, None]
        seg = _segment_terms(lam, h, u[:-1], u[1:]) * np.exp(lam * (t[-1] - t[:-1, None]))
        z = seg.sum(axis=0)
    eta, eta_dot = z.imag / wd, (lam * z).imag / wd
    return residual_from_state(tm, zeta, eta, eta_dot)


def residual_from_state(tm: TargetModes, zeta: float, eta, eta_dot) -> MotionResponse:
    """MotionResponse from a modal state (eta, eta_dot), each shape (3,)."""
    sigma = zeta * tm.omega
    wd = tm.omega * math.sqrt(1 - zeta**2)
    amp = np.sqrt(eta**2 + ((eta_dot + sigma * eta) / wd) ** 2)
    tip = tm.jacobian @ tm.shapes @ eta
    return MotionResponse(
        eta=eta,
        eta_dot=eta_dot,
        energy=float(0.5 * np.sum(eta_dot**2 + tm.omega**2 * eta**2)),
        tip_amplitude=float(np.sum(tm.mode_tip * amp)),
        tip_deflection=float(np.linalg.norm(tip)),
        omega=tm.omega,
        zeta=zeta,
        mode_tip=tm.mode_tip,
        amplitudes=amp,
    )
