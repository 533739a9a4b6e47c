"""The modes along an OCP move's path: the NLP's per-interval parameters and their numpy twin.

The NLP (`ocp_model`) propagates the arm's modal state interval by interval with the modes of
the pose the arm is at (piecewise-frozen, `dynamics.propagation`): interval k has the modes of
a reference path at its mid-time, and the state crosses into the next interval's modes (the
target's after the last) through (d, d'). The reference path is the move the OCP last had
(ruckig's warm start, then its own answer), so the NLP's model follows q(t).

Per interval the parameters are omega_k (3), P_k = Phi_k^T M_k (3, 3) (the forcing
-P_k qdd) and R_k (3, 3), the map of modal coordinates from interval k's modes into the next
ones (Phi_{k+1}^T M_{k+1} Phi_k, the target's after the last interval).

The complex modal state of mode i is z = eta' + sigma eta + i w_d eta; over an interval of
length h with linear forcing, z_end = E z + alpha f_start + beta f_end (`ocp_model`).
"""

from __future__ import annotations

import math

import numpy as np

from dynamics.propagation import pose_modes
from dynamics.response import TargetModes
from dynamics.robot import RobotModel
from planner.motion.ocp_model import PIECE_PARAMS, modal_coefficients


def path_modes(robot: RobotModel, profile, n: int) -> TargetModes:
    """Modes at the mid-time of each of n equal intervals of `profile` (its fractions of the
    duration, which is how the NLP's free-time grid sees them)."""
    frac = (np.arange(n) + 0.5) / n
    return pose_modes(robot, profile.evaluate(frac * profile.duration)[0])


def piece_params(modes: TargetModes, tm: TargetModes) -> np.ndarray:
    """The NLP's per-interval parameters, shape (21 n,), interval after interval."""
    n = modes.omega.shape[0]
    part = modes.participation  # (n, 3, 3)
    nxt_part = np.concatenate([part[1:], tm.participation[None]], axis=0)
    remap = nxt_part @ modes.shapes  # Phi_{k+1}^T M_{k+1} Phi_k
    return np.concatenate([modes.omega, part.reshape(n, 9), remap.reshape(n, 9)], axis=1).ravel()


def unpack(params: np.ndarray, n: int):
    """(omega (n, 3), P (n, 3, 3), R (n, 3, 3)) from `piece_params`."""
    p = np.asarray(params, dtype=float).reshape(n, PIECE_PARAMS)
    return p[:, :3], p[:, 3:12].reshape(n, 3, 3), p[:, 12:21].reshape(n, 3, 3)


def to_z(omega, zeta: float, eta, eta_d):
    """z = eta' + sigma eta + i w_d eta (broadcast over leading axes; last axis the modes)."""
    return eta_d + zeta * omega * eta + 1j * omega * math.sqrt(1 - zeta**2) * eta


def from_z(omega, zeta: float, z):
    """(eta, eta') from z."""
    eta = z.imag / (omega * math.sqrt(1 - zeta**2))
    return eta, z.real - zeta * omega * eta


def propagate_pieces(params: np.ndarray, target_omega, zeta: float, h, acc, z0):
    """The NLP's modal recursion in numpy: the arrival state in the target's modes.

    params : `piece_params` of n intervals; target_omega : (3,) [rad/s]
    h : (K,) [s] -- the interval length, one per move time tried
    acc : (B, n + 1, 3) [rad/s^2] -- knot accelerations of B inputs (zero at both ends)
    z0 : complex (B, 3) -- their departure states in interval 0's modes
    -> complex (K, B, 3)
    """
    acc = np.asarray(acc, dtype=float)
    n = acc.shape[1] - 1
    om, part, remap = unpack(params, n)
    h = np.atleast_1d(np.asarray(h, dtype=float))
    z = np.broadcast_to(np.asarray(z0, dtype=complex), (h.size,) + np.shape(z0)).copy()
    # every interval's coefficients and forcing at once; the recursion itself is sequential
    ex, alpha, beta = modal_coefficients(om[None], zeta, h[:, None, None])  # (K, n, 3)
    f0 = -np.einsum("bkj,kij->kbi", acc[:, :n], part)  # (n, B, 3)
    f1 = -np.einsum("bkj,kij->kbi", acc[:, 1:], part)
    root = math.sqrt(1 - zeta**2)
    om_next = np.vstack([om[1:], np.asarray(target_omega, dtype=float)[None]])
    wd, wd_next = om * root, om_next * root
    for k in range(n):
        z = ex[:, k, None] * z + alpha[:, k, None] * f0[k] + beta[:, k, None] * f1[k]
        eta = z.imag / wd[k]  # (d, d') into the next interval's modes (from_z, to_z)
        eta_d = z.real - zeta * om[k] * eta
        eta, eta_d = eta @ remap[k].T, eta_d @ remap[k].T
        z = eta_d + zeta * om_next[k] * eta + 1j * wd_next[k] * eta
    return z


def arrival_gain(params: np.ndarray, target_omega, zeta: float, h, z0):
    """`propagate_pieces` as a linear map, by backward products of the intervals' real
    (Re z, Im z) transitions: the arrival state per unit knot acceleration and the carried
    departure state, without propagating every unit input forward.

    params : `piece_params` of n intervals; target_omega : (3,) [rad/s]; h : (K,) [s]
    z0 : complex (3,) -- the departure state in interval 0's modes
    -> (G complex (K, 3 (n-1), 3): per unit acceleration [rad/s^2] of knot 1..n-1 and joint
    (row-major), the arrival z of each mode; carried complex (K, 3))
    """
    om, part, remap = unpack(params, len(params) // PIECE_PARAMS)
    n = om.shape[0]
    h = np.atleast_1d(np.asarray(h, dtype=float))
    k_n = h.size
    ex, alpha, beta = modal_coefficients(om[None], zeta, h[:, None, None])  # (K, n, 3)
    root = math.sqrt(1 - zeta**2)
    om_next = np.vstack([om[1:], np.asarray(target_omega, dtype=float)[None]])
    wd, wd_next = om * root, om_next * root
    # T_k: (Re, Im) of z after interval k into the next interval's modes (from_z, remap, to_z)
    t_map = np.zeros((n, 6, 6))
    t_map[:, :3, :3] = remap
    t_map[:, :3, 3:] = ((zeta * om_next)[:, :, None] * remap
                        - remap * (zeta * om)[:, None, :]) / wd[:, None, :]
    t_map[:, 3:, 3:] = wd_next[:, :, None] * remap / wd[:, None, :]
    c_map = np.zeros((k_n, n, 6, 6))  # multiplication by E_k
    idx = np.arange(3)
    c_map[:, :, idx, idx] = ex.real
    c_map[:, :, idx + 3, idx + 3] = ex.real
    c_map[:, :, idx, idx + 3] = -ex.imag
    c_map[:, :, idx + 3, idx] = ex.imag
    # phi[k]: the state after interval k to the arrival (phi[n-1] = I), backwards
    phi = np.empty((k_n, n, 6, 6))
    phi[:, n - 1] = np.eye(6)
    step = t_map[None] @ c_map  # (K, n, 6, 6)
    for k in range(n - 1, 0, -1):
        phi[:, k - 1] = phi[:, k] @ step[:, k]
    out = phi @ t_map[None]  # (K, n, 6, 6): interval k's input to the arrival
    # forcing f = -P qdd: knot j enters interval j at its start (alpha), j - 1 at its end (beta)
    def inject(coef):  # (K, n, 6, 3): (Re, Im) of coef_i times row i of -P_k
        return -np.concatenate([coef.real[..., None] * part[None], coef.imag[..., None]
                                * part[None]], axis=2)
    through = out @ inject(alpha)  # (K, n, 6, 3)
    late = out @ inject(beta)
    g = through[:, 1:] + late[:, :-1]  # knots 1..n-1: (K, n-1, 6, 3)
    gain = g[:, :, :3] + 1j * g[:, :, 3:]  # (K, n-1, mode, joint)
    gain = np.swapaxes(gain, 2, 3).reshape(k_n, 3 * (n - 1), 3)
    z0 = np.asarray(z0, dtype=complex)
    carried = (phi[:, 0] @ step[:, 0]) @ np.concatenate([z0.real, z0.imag])  # (K, 6)
    return gain, carried[:, :3] + 1j * carried[:, 3:]
