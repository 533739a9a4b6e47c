"""The models a move's arrival residual is bounded in: the nominal one, then (robust) a band's.

A robust move (`MoveRequest.band`) bounds its residual in the band's `Band.ocp_models` as well
as in the nominal model, each with its own modes along the path and at the target, its own
damping and its own departure state (the blows' ringing differs between them). The modes of a
model differ from the nominal ones only through the stiffness: M(q) and J(q) are shared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynamics.modal import generalized_modes
from dynamics.propagation import final_states_over_models, pose_modes
from dynamics.response import TargetModes, residual_from_state
from planner.motion.request import MoveRequest


@dataclass(frozen=True)
class MoveModels:
    """zetas (K,); stiffnesses (K, 3) [N m/rad]; states (K, 6) [rad, rad/s], the departure
    state in each; targets: K TargetModes at the target. Model 0 is the nominal one."""

    zetas: np.ndarray
    stiffnesses: np.ndarray
    states: np.ndarray
    targets: tuple

    @property
    def count(self) -> int:
        return int(self.zetas.size)


def with_stiffness(modes: TargetModes, stiffness) -> TargetModes:
    """The same poses' modes under another stiffness (3,) [N m/rad] (M and J unchanged)."""
    m = generalized_modes(modes.mass, np.asarray(stiffness, dtype=float))
    return TargetModes(m.omega, m.shapes, modes.mass, modes.jacobian)


def move_models(request: MoveRequest, tm: TargetModes) -> MoveModels:
    """The nominal model (request's zeta, robot stiffness, current_state; target modes tm),
    then the band's models if the request has a band."""
    zetas = [request.options.zeta]
    stiff = [request.robot.stiffness]
    states = [request.current_state]
    targets = [tm]
    if request.band is not None:
        bz, bk = request.band.ocp_models(request.robot)
        zetas += list(bz)
        stiff += list(bk)
        states += list(request.band_states)
        single = TargetModes(tm.omega[None], tm.shapes[None], tm.mass[None], tm.jacobian[None])
        for k in bk:
            t = with_stiffness(single, k)
            targets.append(TargetModes(t.omega[0], t.shapes[0], tm.mass, tm.jacobian))
    return MoveModels(np.array(zetas, dtype=float), np.array(stiff, dtype=float),
                      np.array(states, dtype=float), tuple(targets))


def path_modes_over(robot, q, stiffnesses) -> list[TargetModes]:
    """Modes at poses q (n, 3) [rad] under each stiffness (K, 3): K TargetModes of n poses."""
    base = pose_modes(robot, q)
    # the robot's own stiffness (the nominal model) gives base's very modes: not solved again
    return [base if np.array_equal(k, robot.stiffness) else with_stiffness(base, k)
            for k in stiffnesses]


def arrival_states(models: MoveModels, robot, profile) -> np.ndarray:
    """(d, d') at arrival in each model, from its departure state, under the model of record:
    (K, 6)."""
    return final_states_over_models(robot, models.zetas, models.stiffnesses, profile,
                                    models.states)


def settle_times(models: MoveModels, states) -> list:
    """Each model's MotionResponse at arrival from its state (K, 6)."""
    out = []
    for tm, z, x in zip(models.targets, models.zetas, np.asarray(states), strict=True):
        p = tm.participation
        out.append(residual_from_state(tm, float(z), p @ x[:3], p @ x[3:]))
    return out


def worst_wait(models: MoveModels, states, tolerance_m: float) -> float:
    """The wait [s] after arrival until every model's tip envelope is below tolerance_m."""
    return max(r.settle_time(tolerance_m) for r in settle_times(models, states))


def worst_envelope(models: MoveModels, states, wait_s: float) -> float:
    """The largest tip envelope [m] over the models wait_s [s] after arrival."""
    return max(float(r.envelope(wait_s)) for r in settle_times(models, states))
