"""What a plan is asked for: the hole pattern, the limits, the start pose and the options."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dynamics.robot import Limits, RobotModel
from planner.band import Band
from planner.budget import Budget
from planner.errors import InvalidParameterError
from planner.motion.request import DEFAULT_TOLERANCE_M, MoveOptions
from planner.pattern import HolePattern
from planner.suitability import UNSUITABLE_ABOVE_M

ORDERINGS = ("optimize", "as_given")
TIMINGS = ("ocp", "ruckig", "toppra")
# the shaped peers: for benchmarks, not in the API
PEER_TIMINGS = ("zvd", "zvd_two", "ei_mean", "ruckig_jerk")
# [s per E_tol]: the OCP's weight of the residual modal energy (planner.motion.request)
DEFAULT_VIBRATION_WEIGHT = MoveOptions().vibration_weight_s
SETTLE_TOLERANCE_M = DEFAULT_TOLERANCE_M  # [m] residual tip amplitude at which the gun fires


def _bad(name: str, value, rule: str):
    raise InvalidParameterError(
        f"options.{name} must be {rule}, got {value!r}",
        [{"field": f"options.{name}", "value": value}],
    )


@dataclass(frozen=True)
class PlanOptions:
    """How to plan (API.md's PlanRequest.options).

    ordering : "optimize" (fast-tsp over move times) or "as_given"
    timing : "ocp" (default, vibration-aware), "ruckig" (jerk-limited) or "toppra" (torque)
    vibration_weight : float, [s per E_tol] -- weight of the residual modal energy in the OCP
        (planner.motion.request.MoveOptions.vibration_weight_s)
    max_tip_deflection_m : float, [m] -- holes above it are unsuitable (and rejected)
    reject_unsuitable : bool -- leave unsuitable holes out of the plan (to `rejected`)
    time_limit_s : float, [s] -- the plan fails past it
    wait : bool -- answer when done (True) or at once with a running plan (the service)
    return_to_start : bool -- end the plan back at the start pose
    settle_tolerance_m : float, [m] -- residual tip amplitude at which the gun fires
    cancel_ringing : bool -- each move starts from the ringing the last rivet left and (OCP)
        cancels it on the way; False plans every move from rest (the first round's OCP: the
        ringing is then waited out), for comparison
    robust : planner.band.Band or None -- an uncertainty band of the arm's stiffness and
        damping: with the OCP timing every move bounds its arrival residual in the band's
        edge models too (`Band.ocp_models`), and each hole fires when the band's worst case
        (its 16 corners and the nominal model) is below the tolerance
    """

    ordering: str = "optimize"
    timing: str = "ocp"
    vibration_weight: float = DEFAULT_VIBRATION_WEIGHT
    max_tip_deflection_m: float = UNSUITABLE_ABOVE_M
    reject_unsuitable: bool = True
    time_limit_s: float = 60.0
    wait: bool = True
    return_to_start: bool = False
    settle_tolerance_m: float = SETTLE_TOLERANCE_M
    cancel_ringing: bool = True
    robust: Band | None = None

    def __post_init__(self):
        if isinstance(self.robust, dict):
            object.__setattr__(self, "robust", Band(**self.robust))
        if self.robust is not None and not isinstance(self.robust, Band):
            _bad("robust", self.robust, "a band {stiffness_rel, zeta_min, zeta_max} or null")
        if self.ordering not in ORDERINGS:
            _bad("ordering", self.ordering, f"one of {list(ORDERINGS)}")
        if self.timing not in TIMINGS + PEER_TIMINGS:
            _bad("timing", self.timing, f"one of {list(TIMINGS)}")
        for name in (
            "vibration_weight",
            "max_tip_deflection_m",
            "time_limit_s",
            "settle_tolerance_m",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                _bad(name, v, "a finite number")
        if self.vibration_weight < 0:
            _bad("vibration_weight", self.vibration_weight, ">= 0")
        for name in ("max_tip_deflection_m", "time_limit_s", "settle_tolerance_m"):
            if getattr(self, name) <= 0:
                _bad(name, getattr(self, name), "> 0")

    def to_dict(self) -> dict:
        d = dict(vars(self))
        d["robust"] = None if self.robust is None else self.robust.to_dict()
        return d


@dataclass(frozen=True, eq=False)
class PlanRequest:
    """A whole plan's inputs (API.md's PlanRequest), defaults filled in.

    pattern : HolePattern; limits : Limits; start_q : ndarray, shape (3,), [rad]
    budget : Budget -- the most work the plan may take (planner.budget)
    """

    pattern: HolePattern
    limits: Limits
    start_q: np.ndarray
    options: PlanOptions = field(default_factory=PlanOptions)
    budget: Budget = field(default_factory=Budget)

    def __post_init__(self):
        q = np.array(self.start_q, dtype=float)
        if q.shape != (3,) or not np.all(np.isfinite(q)):
            raise InvalidParameterError(
                f"start_q must be 3 finite angles, got {np.asarray(self.start_q).tolist()}",
                [{"field": "start_q"}],
            )
        q.setflags(write=False)
        object.__setattr__(self, "start_q", q)

    @staticmethod
    def for_robot(
        robot: RobotModel,
        pattern: HolePattern,
        limits: Limits | None = None,
        start_q=None,
        options: PlanOptions | None = None,
        budget: Budget | None = None,
    ) -> PlanRequest:
        """A request with the robot's limits and home pose where none are given."""
        return PlanRequest(
            pattern=pattern,
            limits=limits or robot.limits,
            start_q=robot.home if start_q is None else start_q,
            options=options or PlanOptions(),
            budget=budget or Budget(),
        )
