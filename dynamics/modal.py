"""Free vibration of the flexible joints (the paper's Eq. 11-12), batched.

K phi = omega^2 M phi, solved as a symmetric generalised eigenproblem by Cholesky reduction;
modes ascending, mass-normalised (Phi^T M Phi = I), each column signed so that its
largest-magnitude entry is positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dynamics.rigid_body import mass_matrix
from dynamics.robot import RobotModel


@dataclass(frozen=True)
class Modes:
    """Modes of a stack of poses.

    omega : ndarray, shape (..., 3), [rad/s] -- ascending natural angular frequencies
    shapes : ndarray, shape (..., 3, 3) -- column i is mode i, mass-normalised
    """

    omega: np.ndarray
    shapes: np.ndarray

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Natural frequencies, shape (..., 3), [Hz]."""
        return self.omega / (2 * math.pi)


def generalized_modes(mass: np.ndarray, stiffness: np.ndarray) -> Modes:
    """Modes of M delta'' + K delta = 0.

    mass : ndarray, shape (..., 3, 3), [kg m^2], symmetric positive definite
    stiffness : ndarray, shape (3,) (diagonal) or (..., 3, 3), [N m/rad]
    """
    stiffness = np.asarray(stiffness, dtype=float)
    k = np.diag(stiffness) if stiffness.ndim == 1 else stiffness
    chol = np.linalg.cholesky(mass)
    inv = np.linalg.inv(chol)  # L^-1, so that A = L^-1 K L^-T is symmetric
    a = inv @ k @ np.swapaxes(inv, -1, -2)
    w2, psi = np.linalg.eigh(0.5 * (a + np.swapaxes(a, -1, -2)))
    shapes = np.swapaxes(inv, -1, -2) @ psi
    idx = np.argmax(np.abs(shapes), axis=-2)[..., None, :]
    sign = np.sign(np.take_along_axis(shapes, idx, axis=-2))
    return Modes(omega=np.sqrt(np.maximum(w2, 0.0)), shapes=shapes * sign)


def modal_analysis(robot: RobotModel, q) -> Modes:
    """Modes at poses q, shape (..., 3), [rad]."""
    return generalized_modes(mass_matrix(robot, q), robot.stiffness)
