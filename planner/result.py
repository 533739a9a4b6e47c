"""What a plan answers (API.md's Plan, less what the service adds: id, status, links)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.request import PlanRequest
from planner.suitability import HoleVerdict
from planner.trajectory import PlanTrajectory


@dataclass(frozen=True)
class PlannedHole:
    """A hole in planned order, with its clock times and the move that brought the arm there.

    arrival_s : [s] the move ends; fire_s : [s] the first blow (after any settling);
    departure_s : [s] the last blow's window ends; residual_tip_m : [m] residual tip
    amplitude at arrival; move_backend, move_status : what timed the move
    """

    verdict: HoleVerdict
    arrival_s: float
    fire_s: float
    departure_s: float
    residual_tip_m: float
    move_backend: str
    move_status: str


@dataclass(frozen=True)
class Rejection:
    """A hole left out of the plan: its class and why."""

    id: str
    cls: str
    reason: str


@dataclass(frozen=True)
class PlanSummary:
    """API.md's summary; times [s], torques [N m] (rigid-body, no impact), deflections [m].

    cycle_time_s = motion_time_s + settling_time_s + riveting_time_s: moving, waiting at the
    holes for the vibration to settle before the first blow, and the blow trains

    max_abs_torque_nm : ndarray, shape (3,) -- of tau_total (rigid + impact)
    max_abs_rigid_torque_nm : ndarray, shape (3,) -- of tau_rigid, held to the limits
    warnings : tuple of str -- e.g. holes whose resonance margin is below 5 % (planner.resonance)
    """

    n_holes: int
    n_planned: int
    n_rejected: int
    cycle_time_s: float
    motion_time_s: float
    riveting_time_s: float
    settling_time_s: float
    max_abs_torque_nm: np.ndarray
    max_abs_rigid_torque_nm: np.ndarray
    max_tip_deflection_m: float
    max_residual_vibration_m: float
    solve_time_s: float
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A finished plan.

    order : ids of the planned holes in riveting order
    holes : PlannedHole per planned hole, in that order
    rejected : holes left out, in request order
    stage_times_s : wall time per stage (verdicts, ordering, moves, dwell, validation)
    """

    request: PlanRequest
    order: tuple[str, ...]
    holes: tuple[PlannedHole, ...]
    rejected: tuple[Rejection, ...]
    summary: PlanSummary
    trajectory: PlanTrajectory
    stage_times_s: dict
