"""Everything the model says about one pose (what `POST /v1/analysis/pose` answers)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynamics.impact import Gun
from dynamics.kinematics import _as_poses, fk, jacobian
from dynamics.modal import modal_analysis
from dynamics.response import impact_response
from dynamics.rigid_body import coriolis, gravity, inverse_dynamics, mass_matrix
from dynamics.robot import RobotModel


@dataclass(frozen=True)
class PoseAnalysis:
    """One pose's kinematics, dynamics, modes and riveting response (SI units).

    position : (3,) [m]; jacobian : (3, 3) [m/rad]; mass_matrix : (3, 3) [kg m^2];
    coriolis, gravity, torque : (3,) [N m] (torque = M qdd + H + G, no impact);
    natural_frequencies_hz : (3,) ascending; mode_shapes : (3, 3), columns, mass-normalised;
    peak_deflection_rad : (3,); peak_tip_deflection_m : float;
    impact_torque_nm : (3,) -- J^T e F0, the impact torque at the peak of a blow.
    """

    position: np.ndarray
    jacobian: np.ndarray
    mass_matrix: np.ndarray
    coriolis: np.ndarray
    gravity: np.ndarray
    torque: np.ndarray
    natural_frequencies_hz: np.ndarray
    mode_shapes: np.ndarray
    peak_deflection_rad: np.ndarray
    peak_tip_deflection_m: float
    impact_torque_nm: np.ndarray

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()}


def analyse_pose(robot: RobotModel, q, qd=None, qdd=None, gun: Gun | None = None) -> PoseAnalysis:
    """Analyse one pose q (3,) [rad] moving at qd (3,) [rad/s], qdd (3,) [rad/s^2]."""
    gun = gun or Gun()
    q = _as_poses(q).reshape(3)
    qd = np.zeros(3) if qd is None else _as_poses(qd, "qd").reshape(3)
    qdd = np.zeros(3) if qdd is None else _as_poses(qdd, "qdd").reshape(3)
    modes = modal_analysis(robot, q[None])
    resp = impact_response(robot, q[None], gun)
    jac = jacobian(robot, q)
    return PoseAnalysis(
        position=fk(robot, q),
        jacobian=jac,
        mass_matrix=mass_matrix(robot, q),
        coriolis=coriolis(robot, q, qd),
        gravity=gravity(robot, q),
        torque=inverse_dynamics(robot, q, qd, qdd),
        natural_frequencies_hz=modes.frequencies_hz[0],
        mode_shapes=modes.shapes[0],
        peak_deflection_rad=resp.peak_deflection[0],
        peak_tip_deflection_m=float(resp.peak_tip_deflection[0]),
        impact_torque_nm=jac.T @ gun.push_direction() * gun.force_n,
    )
