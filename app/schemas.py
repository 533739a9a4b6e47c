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

from pydantic import BaseModel, ConfigDict, Field

from dynamics.impact import Gun as CoreGun
from dynamics.kinematics import BRANCHES
from dynamics.robot import Limits as CoreLimits
from dynamics.robot import RobotModel
from planner.pattern import HolePattern as CoreHolePattern
from planner.pattern import pattern_from_dict
from planner.request import ORDERINGS, TIMINGS
from planner.request import PlanOptions as CorePlanOptions
from planner.request import PlanRequest as CorePlanRequest
from planner.suitability import CLASSES, HoleVerdict
from planner.trajectory import PHASES

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
# a character that is not whitespace to Python's str.strip(), spelled the same for JSON Schema's
# (ECMA 262) regular expressions and Python's: \S differs between them (\x85, \x1c-\x1f)
NOT_BLANK = (r"[^\t-\r\x1c-\x20\x85\xa0\u1680\u2000-\u200a\u2028\u2029\u202f\u205f"
             r"\u3000]")
PositiveVec3 = Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=3, max_length=3)]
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

    force_n: float = Field(_GUN.force_n, gt=0, description="peak force of each blow [N]")
    direction: Vec3 | None = Field(None, description="unit push direction, base frame")
    frequency_hz: float = Field(_GUN.frequency_hz, gt=0, description="blow rate [Hz]")
    blows: int = Field(_GUN.blows, ge=1, le=10_000, description="blows per rivet")
    pulse_width_s: float = Field(_GUN.pulse_width_s, gt=0,
                                 description="half-sine width [s], below 1 / frequency_hz")
    damping_ratio: float = Field(_GUN.damping_ratio, ge=0, lt=1,
                                 description="modal damping ratio")


class Hole(_In):
    id: str = Field(min_length=1, pattern=NOT_BLANK, description="unique within the pattern, "
                    "not blank")
    position: Vec3 = Field(description="panel frame [m]")
    normal: Vec3 | None = Field(None, description="unit push direction into the panel, "
                                                  "panel frame; null: none")


class PanelFrame(_In):
    """Pose of the panel frame in the robot base frame; R = Rz(yaw) Ry(pitch) Rx(roll)."""

    translation: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="[m]")
    rpy: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="roll, pitch, yaw "
                                                                           "[rad]")


class HolePattern(_In):
    holes: list[Hole] = Field(min_length=1, description="1 to RIVETPLAN_MAX_HOLES holes")
    frame: PanelFrame = Field(default_factory=PanelFrame)
    gun: Gun = Field(default_factory=Gun)


class Limits(_In):
    """Per-joint limits, j1..j3; each null one is the robot's."""

    velocity: PositiveVec3 | None = Field(None, description="[rad/s]")
    acceleration: PositiveVec3 | None = Field(None, description="[rad/s^2]")
    jerk: PositiveVec3 | None = Field(None, description="[rad/s^3]")
    torque: PositiveVec3 | None = Field(None, description="rigid-body torque [N m]")


class PlanOptions(_In):
    ordering: Literal[ORDERINGS] = _OPTIONS.ordering  # type: ignore[valid-type]
    timing: Literal[TIMINGS] = _OPTIONS.timing  # type: ignore[valid-type]
    vibration_weight: float = Field(_OPTIONS.vibration_weight, ge=0,
                                    description="weight of the residual vibration in the OCP")
    max_tip_deflection_m: float = Field(_OPTIONS.max_tip_deflection_m, gt=0,
                                        description="holes above it are unsuitable [m]")
    reject_unsuitable: bool = _OPTIONS.reject_unsuitable
    time_limit_s: float = Field(_OPTIONS.time_limit_s, gt=0,
                                description="[s]; capped to RIVETPLAN_TIME_LIMIT_S")
    wait: bool = Field(_OPTIONS.wait, description="false: answer 202 at once, plan in the "
                                                  "background")
    return_to_start: bool = Field(_OPTIONS.return_to_start,
                                  description="end the plan back at start_q")
    settle_tolerance_m: float = Field(_OPTIONS.settle_tolerance_m, gt=0,
                                      description="residual tip amplitude at which the gun "
                                                  "fires [m]")


_EXAMPLE_PLAN = {  # three holes of examples/curved_panel.json: plans in about a second
    "holes": [{"id": f"s6-06{k}", "position": [-0.5646424733950354, 0.225 + 0.025 * k,
                                                0.17466438509032167],
               "normal": [0.5646424733950354, 0.0, 0.8253356149096783]} for k in range(3)],
    "frame": {"translation": [0.55, 0.0, -0.15], "rpy": [0.0, 1.5707963267948966, 0.0]},
    "options": {"timing": "toppra"},
}


class PlanRequest(HolePattern):
    model_config = ConfigDict(**_In.model_config, json_schema_extra={"examples": [_EXAMPLE_PLAN]})

    limits: Limits = Field(default_factory=Limits)
    start_q: Vec3 | None = Field(None, description="[rad]; null: the robot's home")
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
    riveting_time_s: float = Field(description="the blow trains [s]")
    settling_time_s: float = Field(description="waiting at the holes for the vibration to "
                                   "settle before the first blow [s]; cycle_time_s = "
                                   "motion_time_s + settling_time_s + riveting_time_s")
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


class HoleEvent(_Out):
    """When the gun works at one planned hole, on the trajectory's clock (time_from_start)."""

    index: int = Field(ge=0, description="position in the order (the `hole` channel)")
    id: str
    arrival_s: float = Field(description="the move ends [s]")
    fire_s: float = Field(description="the first blow [s]")
    departure_s: float = Field(description="the blow train's window ends [s]")


class TrajectoryColumns(_Out):
    """format=json: every channel, columnar."""

    joint_names: list[str] = Field(min_length=3, max_length=3)
    rate_hz: float
    t: list[float] = Field(description="[s]")
    q: list[Vec3] = Field(description="[rad]")
    qd: list[Vec3] = Field(description="[rad/s]")
    qdd: list[Vec3] = Field(description="[rad/s^2]")
    tau_rigid: list[Vec3] = Field(description="M qdd + H + G [N m]")
    tau_gravity: list[Vec3] = Field(description="G [N m]")
    tau_impact: list[Vec3] = Field(description="J^T e F(t) while the gun fires [N m]")
    tau_total: list[Vec3] = Field(description="tau_rigid + tau_impact [N m]")
    deflection: list[Vec3] = Field(description="the flexible joints' lag [rad]")
    phase: list[Literal[PHASES]]  # type: ignore[valid-type]
    hole: list[int] = Field(description="index into the order, or -1 while moving")
    events: list[HoleEvent] = Field(description="per planned hole, in order")


class Time(_Out):
    """builtin_interfaces/Time."""

    sec: int
    nanosec: int = Field(ge=0, lt=1_000_000_000)


class Header(_Out):
    """std_msgs/Header: stamp zero (the controller starts the trajectory on receipt)."""

    stamp: Time
    frame_id: str = Field(description="the robot's base frame (RIVETPLAN_BASE_FRAME)")


class Duration(_Out):
    """builtin_interfaces/Duration."""

    sec: int
    nanosec: int = Field(ge=0, lt=1_000_000_000)


class JointTrajectoryPoint(_Out):
    """trajectory_msgs/JointTrajectoryPoint."""

    positions: Vec3 = Field(description="[rad]")
    velocities: Vec3 = Field(description="[rad/s]")
    accelerations: Vec3 = Field(description="[rad/s^2]")
    effort: list[float] = Field(min_length=0, max_length=3, description="empty (effort=none), "
                                "or 3 torques [N m]: tau_rigid (effort=rigid) or tau_total "
                                "(effort=total)")
    time_from_start: Duration


class JointTrajectory(_Out):
    """format=joint_trajectory: ROS 2 trajectory_msgs/msg/JointTrajectory as JSON (header,
    joint_names, points), with the companion keys events, phase and hole, which are not message
    fields."""

    header: Header
    joint_names: list[str] = Field(min_length=3, max_length=3)
    points: list[JointTrajectoryPoint]
    events: list[HoleEvent] = Field(description="per planned hole, in order")
    phase: list[Literal[PHASES]] = Field(description="per point")  # type: ignore[valid-type]
    hole: list[int] = Field(description="per point: index into the order, or -1")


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
                         max_time_limit_s: float) -> CorePlanRequest:
    """The core's plan request; limits and start pose default to the robot's, the time limit
    is capped to the service's."""
    pattern = to_core_pattern(model, max_holes)
    given = model.limits.model_dump()
    limits = CoreLimits(**{k: robot.limits.to_dict()[k] if v is None else v
                           for k, v in given.items()})
    options = model.options.model_dump()
    options["time_limit_s"] = min(options["time_limit_s"], max_time_limit_s)
    return CorePlanRequest.for_robot(robot, pattern, limits, model.start_q,
                                     CorePlanOptions(**options))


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
    summary = result.get("summary")
    if summary is not None and "settling_time_s" not in summary:  # stored before it existed
        summary = {**summary, "settling_time_s": summary["cycle_time_s"]
                   - summary["motion_time_s"] - summary["riveting_time_s"]}
    return {"id": plan_id, "created": created, "status": status, "progress": progress,
            "error": error, "request": request, "summary": summary,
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
