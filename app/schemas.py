"""Request and response models of the HTTP API (API.md), and the one place where they convert
to and from the core's types. Pydantic lives here and nowhere else.

Request models check shape and type (strict: no strings for numbers, no booleans for numbers,
no NaN or Infinity, no unknown fields); every rule about values (unit normals, unique ids,
positive limits, the gun's pulse shorter than its period, the hole count) is the core's, applied
by the `to_core_*` functions through `planner.pattern.pattern_from_dict` and the core's own
constructors, so no rule is written twice. Defaults are read from the core's types.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, RootModel

from dynamics.impact import Gun as CoreGun
from dynamics.kinematics import BRANCHES
from dynamics.robot import Limits as CoreLimits
from dynamics.robot import RobotModel
from planner.budget import Budget
from planner.pattern import HolePattern as CoreHolePattern
from planner.pattern import pattern_from_dict
from planner.request import ORDERINGS, TIMINGS
from planner.request import PlanOptions as CorePlanOptions
from planner.request import PlanRequest as CorePlanRequest
from planner.suitability import CLASSES, HoleVerdict
from planner.trajectory import PHASES

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]

# Bounds of the request's numbers (422 with the bound named): physical ranges far wider than
# any cell's, narrow enough that no value overflows a solver. What scales the work beyond
# them (tiny limits, many blows at a low rate) is the budget's (planner.budget, 413).
MAX_COORD_M = 100.0  # positions, translations [m]
MAX_ANGLE_RAD = 100.0  # rpy, start_q [rad]
LIMIT_MAX = {"velocity": 1e3, "acceleration": 1e5, "jerk": 1e7, "torque": 1e6}
GUN_BOUNDS = {"force_n": (0.0, 1e6), "frequency_hz": (0.5, 1000.0), "blows": (1, 10_000),
              "pulse_width_s": (1e-6, 1.0)}
MAX_ID_CHARS = 200


def _scalar_values(value: str) -> str:
    """Refuse strings that are not Unicode scalar values (lone surrogates, which JSON's
    backslash-u escapes can spell but UTF-8 cannot store)."""
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise ValueError(f"must be valid Unicode (no lone surrogate; {exc.reason} at "
                         f"character {exc.start})") from None
    return value


Text = Annotated[str, AfterValidator(_scalar_values)]
Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M)]
Angle = Annotated[float, Field(ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD)]
CoordVec = Annotated[list[Coord], Field(min_length=3, max_length=3)]
AngleVec = Annotated[list[Angle], Field(min_length=3, max_length=3)]
UnitVec = Annotated[list[Annotated[float, Field(ge=-2.0, le=2.0)]],
                    Field(min_length=3, max_length=3)]


def _limit_vec(name: str):
    return Annotated[list[Annotated[float, Field(gt=0.0, le=LIMIT_MAX[name])]],
                     Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]
Branch = Literal[BRANCHES]  # type: ignore[valid-type]
HoleClass = Literal[CLASSES]  # type: ignore[valid-type]

_GUN = CoreGun()
_OPTIONS = CorePlanOptions()


class _In(BaseModel):
    """A request body: strict types, finite numbers, no unknown fields; in the OpenAPI output
    form (the request echoed in a Plan) every field is required."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False,
                              json_schema_serialization_defaults_required=True)


class _Out(BaseModel):
    model_config = ConfigDict(populate_by_name=True,
                              json_schema_serialization_defaults_required=True)


# -- requests ----------------------------------------------------------------------------------
class Gun(_In):
    """The rivet gun (SI). `direction`: unit push direction in the base frame; null: the
    hole's normal where it has one, else (1, 0, 0)."""

    force_n: float = Field(_GUN.force_n, gt=GUN_BOUNDS["force_n"][0],
                           le=GUN_BOUNDS["force_n"][1], description="peak force of each blow [N]")
    direction: UnitVec | None = Field(None, description="unit push direction, base frame")
    frequency_hz: float = Field(_GUN.frequency_hz, ge=GUN_BOUNDS["frequency_hz"][0],
                                le=GUN_BOUNDS["frequency_hz"][1], description="blow rate [Hz]")
    blows: int = Field(_GUN.blows, ge=GUN_BOUNDS["blows"][0], le=GUN_BOUNDS["blows"][1],
                       description="blows per rivet (blows x samples per blow: "
                                   "RIVETPLAN_MAX_SAMPLES_PER_RIVET)")
    pulse_width_s: float = Field(_GUN.pulse_width_s, ge=GUN_BOUNDS["pulse_width_s"][0],
                                 le=GUN_BOUNDS["pulse_width_s"][1],
                                 description="half-sine width [s]")
    damping_ratio: float = Field(_GUN.damping_ratio, ge=0.0, lt=1.0,
                                 description="modal damping ratio")


class Hole(_In):
    id: Text = Field(max_length=MAX_ID_CHARS, description="unique within the pattern")
    position: CoordVec = Field(description="panel frame [m]")
    normal: UnitVec | None = Field(None, description="unit push direction into the panel, "
                                                  "panel frame; null: none")


class PanelFrame(_In):
    """Pose of the panel frame in the robot base frame; R = Rz(yaw) Ry(pitch) Rx(roll)."""

    translation: CoordVec = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="[m]")
    rpy: AngleVec = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="roll, pitch, yaw "
                                                                           "[rad]")


class HolePattern(_In):
    holes: list[Hole] = Field(min_length=1, description="1 to RIVETPLAN_MAX_HOLES holes")
    frame: PanelFrame = Field(default_factory=PanelFrame)
    gun: Gun = Field(default_factory=Gun)


class Limits(_In):
    """Per-joint limits, j1..j3; each null one is the robot's."""

    velocity: _limit_vec("velocity") | None = Field(None, description="[rad/s]")
    acceleration: _limit_vec("acceleration") | None = Field(None, description="[rad/s^2]")
    jerk: _limit_vec("jerk") | None = Field(None, description="[rad/s^3]")
    torque: _limit_vec("torque") | None = Field(None, description="rigid-body torque [N m]")


class PlanOptions(_In):
    ordering: Literal[ORDERINGS] = _OPTIONS.ordering  # type: ignore[valid-type]
    timing: Literal[TIMINGS] = _OPTIONS.timing  # type: ignore[valid-type]
    vibration_weight: float = Field(_OPTIONS.vibration_weight, ge=0.0, le=1e6,
                                    description="weight of the residual vibration in the OCP")
    max_tip_deflection_m: float = Field(_OPTIONS.max_tip_deflection_m, gt=0.0, le=1.0,
                                        description="holes above it are unsuitable [m]")
    reject_unsuitable: bool = _OPTIONS.reject_unsuitable
    time_limit_s: float = Field(_OPTIONS.time_limit_s, gt=0.0,
                                description="[s]; capped to RIVETPLAN_TIME_LIMIT_S")
    wait: bool = Field(_OPTIONS.wait, description="false: answer 202 at once, plan in the "
                                                  "background")
    return_to_start: bool = Field(_OPTIONS.return_to_start,
                                  description="end the plan back at start_q")
    settle_tolerance_m: float = Field(_OPTIONS.settle_tolerance_m, ge=1e-9, le=1.0,
                                      description="residual tip amplitude at which the gun "
                                                  "fires [m]")
    cancel_ringing: bool = Field(_OPTIONS.cancel_ringing,
                                 description="each move starts in the ringing the last rivet "
                                             "left and cancels it on the way (ocp); false: "
                                             "moves planned from rest, the ringing waited out")


class PlanRequest(HolePattern):
    limits: Limits = Field(default_factory=Limits)
    start_q: AngleVec | None = Field(None, description="[rad]; null: the robot's home")
    options: PlanOptions = Field(default_factory=PlanOptions)


class PoseRequest(_In):
    q: Vec3 = Field(description="[rad]")
    qd: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="[rad/s]")
    qdd: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="[rad/s^2]")
    gun: Gun = Field(default_factory=Gun)


# -- responses ---------------------------------------------------------------------------------
class ErrorInfo(_Out):
    code: str = Field(description="snake_case")
    message: str
    details: list[dict[str, Any]]


class Error(_Out):
    error: ErrorInfo


class Health(_Out):
    status: Literal["ok"]


class Ready(_Out):
    status: Literal["ready"]


class Link(_Out):
    mass_kg: float
    length_m: float
    com_m: Vec3
    inertia_kgm2: Mat3


class LimitsOut(_Out):
    velocity: Vec3
    acceleration: Vec3
    jerk: Vec3
    torque: Vec3


class Robot(_Out):
    name: str
    n_dof: int
    links: list[Link]
    stiffness_nm_per_rad: Vec3
    limits: LimitsOut
    gravity_m_s2: float
    joint_min_rad: Vec3
    joint_max_rad: Vec3
    home_q_rad: Vec3


class PoseAnalysis(_Out):
    position: Vec3
    jacobian: Mat3
    mass_matrix: Mat3
    coriolis: Vec3
    gravity: Vec3
    torque: Vec3
    natural_frequencies_hz: Vec3
    mode_shapes: Mat3
    peak_deflection_rad: Vec3
    peak_tip_deflection_m: float
    impact_torque_nm: Vec3


class HoleVerdictOut(_Out):
    id: str
    reachable: bool
    branch: Branch | None
    q: Vec3 | None
    peak_deflection_rad: Vec3 | None
    peak_tip_deflection_m: float | None
    natural_frequencies_hz: Vec3 | None
    cls: HoleClass = Field(alias="class")
    reason: str | None


class Suitability(_Out):
    holes: list[HoleVerdictOut]


class PlannedHoleOut(HoleVerdictOut):
    arrival_s: float
    departure_s: float
    fire_s: float = Field(description="first blow [s]")
    residual_tip_m: float = Field(description="residual tip vibration at arrival [m]")
    move_backend: str
    move_status: str


class RejectionOut(_Out):
    id: str
    cls: HoleClass = Field(alias="class")
    reason: str


class Summary(_Out):
    n_holes: int
    n_planned: int
    n_rejected: int
    cycle_time_s: float
    motion_time_s: float
    riveting_time_s: float
    max_abs_torque_nm: Vec3 = Field(description="of tau_total (rigid + impact)")
    max_abs_rigid_torque_nm: Vec3 = Field(description="of tau_rigid, held to the limits")
    max_tip_deflection_m: float
    max_residual_vibration_m: float
    solve_time_s: float


class PlanLinks(_Out):
    self_: str = Field(alias="self")
    trajectory: str
    plots: str


class Plan(_Out):
    id: str
    created: datetime
    status: Literal["running", "done", "failed"]
    progress: float = Field(ge=0, le=1)
    error: ErrorInfo | None
    request: PlanRequest = Field(description="as understood, defaults filled in")
    summary: Summary | None = Field(description="null until done")
    order: list[str]
    holes: list[PlannedHoleOut]
    rejected: list[RejectionOut]
    links: PlanLinks


class PlanListItem(_Out):
    id: str
    created: datetime
    status: Literal["running", "done", "failed"]
    summary: Summary | None


class PlanList(_Out):
    plans: list[PlanListItem]


class TrajectoryColumns(_Out):
    """format=json"""

    joint_names: list[str]
    rate_hz: float
    t: list[float]
    q: list[Vec3]
    qd: list[Vec3]
    qdd: list[Vec3]
    tau_rigid: list[Vec3]
    tau_gravity: list[Vec3]
    tau_impact: list[Vec3]
    tau_total: list[Vec3]
    deflection: list[Vec3]
    phase: list[Literal[PHASES]]  # type: ignore[valid-type]
    hole: list[int]


class Duration(_Out):
    sec: int
    nanosec: int = Field(ge=0, lt=1_000_000_000)


class JointTrajectoryPoint(_Out):
    positions: Vec3
    velocities: Vec3
    accelerations: Vec3
    effort: Vec3
    time_from_start: Duration


class JointTrajectory(_Out):
    """format=joint_trajectory: ROS trajectory_msgs/JointTrajectory as JSON."""

    joint_names: list[str]
    points: list[JointTrajectoryPoint]


class TrajectoryDownload(RootModel[TrajectoryColumns | JointTrajectory]):
    """A JSON download: TrajectoryColumns (format=json) or JointTrajectory."""


class MapField(_Out):
    unit: str
    label: str


class MapStatisticsOut(_Out):
    percentiles: list[float] = Field(description="[%]")
    values: dict[str, list[float]] = Field(description="field -> value at each percentile")


class MapBuild(_Out):
    software_version: str
    built_at: str = Field(description="ISO 8601, UTC")
    build_seconds: float | None = Field(description="[s]; null when not recorded")


class MapInfo(_Out):
    name: str
    robot: dict[str, Any] = Field(description="the robot model it was built for")
    gun: dict[str, Any] = Field(description="the gun it was built for")
    push_direction: Vec3 = Field(description="the gun's push direction, base frame")
    grid: dict[str, Any]
    build: MapBuild
    fields: dict[str, MapField] = Field(description="the quantities a slice can show")
    statistics: MapStatisticsOut


# -- conversions -------------------------------------------------------------------------------
def to_core_gun(model: Gun) -> CoreGun:
    return CoreGun(**model.model_dump())


def to_core_pattern(model: HolePattern, max_holes: int) -> CoreHolePattern:
    """The core's pattern (its validation: PatternError, TooLargeError)."""
    return pattern_from_dict(model.model_dump(include={"holes", "frame", "gun"}), max_holes)


def to_core_plan_request(model: PlanRequest, robot: RobotModel, max_holes: int,
                         max_time_limit_s: float, budget: Budget | None = None
                         ) -> CorePlanRequest:
    """The core's plan request; limits and start pose default to the robot's, the time limit
    is capped to the service's."""
    pattern = to_core_pattern(model, max_holes)
    given = model.limits.model_dump()
    limits = CoreLimits(**{k: robot.limits.to_dict()[k] if v is None else v
                           for k, v in given.items()})
    options = model.options.model_dump()
    options["time_limit_s"] = min(options["time_limit_s"], max_time_limit_s)
    return CorePlanRequest.for_robot(robot, pattern, limits, model.start_q,
                                     CorePlanOptions(**options), budget)


def robot_to_dict(robot: RobotModel) -> dict:
    links = [{"mass_kg": float(m), "length_m": float(a), "com_m": c.tolist(),
              "inertia_kgm2": i.tolist()}
             for m, a, c, i in zip(robot.masses, robot.lengths, robot.com, robot.inertia,
                                   strict=True)]
    return {"name": robot.name, "n_dof": len(robot.masses), "links": links,
            "stiffness_nm_per_rad": robot.stiffness.tolist(),
            "limits": robot.limits.to_dict(), "gravity_m_s2": robot.gravity,
            "joint_min_rad": robot.joint_min.tolist(), "joint_max_rad": robot.joint_max.tolist(),
            "home_q_rad": robot.home.tolist()}


def verdicts_to_dict(verdicts: tuple[HoleVerdict, ...]) -> dict:
    return {"holes": [v.to_dict() for v in verdicts]}


def plan_links(plan_id: str) -> dict:
    base = f"/v1/plans/{plan_id}"
    return {"self": base, "trajectory": f"{base}/trajectory", "plots": f"{base}/plot.png"}


def plan_body(plan_id: str, created: datetime, status: str, progress: float, request: dict,
              result: dict | None, error: dict | None) -> dict:
    """The Plan body of API.md from what the store holds."""
    result = result or {}
    return {"id": plan_id, "created": created, "status": status, "progress": progress,
            "error": error, "request": request, "summary": result.get("summary"),
            "order": result.get("order", []), "holes": result.get("holes", []),
            "rejected": result.get("rejected", []), "links": plan_links(plan_id)}


def map_to_dict(vmap, fields: dict) -> dict:
    """The map's metadata (robot, gun, grid, how it was built) and its statistics.

    fields : dynamics.vibration_map.FIELDS (name -> (array, component, unit, label))
    """
    meta = vmap.metadata
    seconds = meta.get("build_seconds")
    finite = isinstance(seconds, int | float) and math.isfinite(seconds)
    return {"name": "default", "robot": meta["robot"], "gun": meta["gun"],
            "push_direction": meta["push_direction"], "grid": meta["grid"],
            "build": {"software_version": meta["software_version"], "built_at": meta["built_at"],
                      "build_seconds": seconds if finite else None},
            "fields": {n: {"unit": f[2], "label": f[3]} for n, f in fields.items()},
            "statistics": vmap.statistics().to_dict()}
