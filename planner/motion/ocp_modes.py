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
    for k in range(n):
        ex, alpha, beta = (c[:, None, :] for c in modal_coefficients(om[k], zeta, h[:, None]))
        f0 = -(acc[:, k, :] @ part[k].T)[None]  # (1, B, 3)
        f1 = -(acc[:, k + 1, :] @ part[k].T)[None]
        z = ex * z + alpha * f0 + beta * f1
        eta, eta_d = from_z(om[k], zeta, z)
        nxt = om[k + 1] if k + 1 < n else np.asarray(target_omega, dtype=float)
        z = to_z(nxt, zeta, eta @ remap[k].T, eta_d @ remap[k].T)
    return z
