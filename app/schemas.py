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

from pydantic import BaseModel, ConfigDict, Field, RootModel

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

    force_n: float = Field(_GUN.force_n, description="peak force of each blow [N]")
    direction: Vec3 | None = Field(None, description="unit push direction, base frame")
    frequency_hz: float = Field(_GUN.frequency_hz, description="blow rate [Hz]")
    blows: int = Field(_GUN.blows, description="blows per rivet")
    pulse_width_s: float = Field(_GUN.pulse_width_s, description="half-sine width [s]")
    damping_ratio: float = Field(_GUN.damping_ratio, description="modal damping ratio")


class Hole(_In):
    id: str = Field(description="unique within the pattern")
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

    velocity: Vec3 | None = Field(None, description="[rad/s]")
    acceleration: Vec3 | None = Field(None, description="[rad/s^2]")
    jerk: Vec3 | None = Field(None, description="[rad/s^3]")
    torque: Vec3 | None = Field(None, description="rigid-body torque [N m]")


class PlanOptions(_In):
    ordering: Literal[ORDERINGS] = _OPTIONS.ordering  # type: ignore[valid-type]
    timing: Literal[TIMINGS] = _OPTIONS.timing  # type: ignore[valid-type]
    vibration_weight: float = Field(_OPTIONS.vibration_weight,
                                    description="weight of the residual vibration in the OCP")
    max_tip_deflection_m: float = Field(_OPTIONS.max_tip_deflection_m,
                                        description="holes above it are unsuitable [m]")
    reject_unsuitable: bool = _OPTIONS.reject_unsuitable
    time_limit_s: float = Field(_OPTIONS.time_limit_s,
                                description="[s]; capped to RIVETPLAN_TIME_LIMIT_S")
    wait: bool = Field(_OPTIONS.wait, description="false: answer 202 at once, plan in the "
                                                  "background")
    return_to_start: bool = Field(_OPTIONS.return_to_start,
                                  description="end the plan back at start_q")
    settle_tolerance_m: float = Field(_OPTIONS.settle_tolerance_m,
                                      description="residual tip amplitude at which the gun "
                                                  "fires [m]")
    cancel_ringing: bool = Field(_OPTIONS.cancel_ringing,
                                 description="each move starts in the ringing the last rivet "
                                             "left and cancels it on the way (ocp); false: "
                                             "moves planned from rest, the ringing waited out")


class PlanRequest(HolePattern):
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


class BandOut(_Out):
    """The identified 95 % band (the default band of the plan's `robust` option)."""

    stiffness_rel: Vec3 = Field(description="+- relative half-width per joint (0.01 = 1 %)")
    stiffness_pct: Vec3 = Field(description="the same in %")
    damping_ratio: list[float] = Field(min_length=2, max_length=2, description="[low, high]")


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
    damping_ratio: float = Field(description="modal damping of every mode: the default of "
                                             "every request's gun.damping_ratio")
    source: str = Field(description="the robot file (RIVETPLAN_ROBOT_FILE), or builtin:<name>")
    fingerprint: str = Field(description="sha256 of the dynamics and damping; a map built for "
                                         "this robot has the same")
    tool_mass_kg: float | None = Field(description="identified tool mass (in link 3), or null")
    identified_band: BandOut | None = Field(description="the identification's 95 % band, or "
                                                        "null for a robot not identified")


# -- ring-down records and identification (POST /v1/robot/identify) ---------------------------
class RecordSensor(_In):
    """The accelerometer: axes of the base frame, or of a stated frame (a_base = R a_sensor)."""

    frame: Literal["base", "sensor"] = "base"
    rotation: Mat3 | None = Field(None, description="R, for frame 'sensor'")
    full_scale_m_s2: float | None = Field(None, description="range; a sample at it is "
                                                            "clipped [m/s^2]")


class RecordGun(_In):
    force_n: float = Field(_GUN.force_n, description="peak force of each blow [N]")
    frequency_hz: float = Field(_GUN.frequency_hz, description="blow rate [Hz]")
    blows: int = Field(_GUN.blows, description="blows")
    pulse_width_s: float = Field(_GUN.pulse_width_s, description="half-sine width [s]")


class RecordExcitation(_In):
    """The gun's blow train (force known; first blow at time_s), or a tap (free decay after
    time_s)."""

    kind: Literal["blows", "tap"]
    time_s: float = Field(0.0, description="first blow (or the tap) after the first sample [s]")
    direction: Vec3 = Field(default_factory=lambda: [1.0, 0.0, 0.0],
                            description="unit push direction, base frame")
    gun: RecordGun = Field(default_factory=RecordGun)


class RingDownRecordIn(_In):
    """One ring-down record (the JSON record format). Non-finite samples and a missing pose or
    sample rate pass the schema so that the 422 names the record and the field."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=True,
                              json_schema_serialization_defaults_required=True)

    format: Literal["rivetplan.ring_down"] = "rivetplan.ring_down"
    version: int = 1
    name: str = Field(description="names the record in errors and in the fit")
    pose_rad: Vec3 | None = Field(None, description="required: the pose [rad]")
    sample_rate_hz: float | None = Field(None, description="required [Hz]")
    sensor: RecordSensor = Field(default_factory=RecordSensor)
    excitation: RecordExcitation | None = Field(None, description="required")
    samples_m_s2: list[list[float]] = Field(description="n rows of (ax, ay, az) [m/s^2]")
    t_s: list[float] | None = Field(None, description="optional sample times [s], checked "
                                                      "against sample_rate_hz")


class IdentifyRequest(_In):
    records: list[RingDownRecordIn] = Field(min_length=1, description="1 to "
                                            "RIVETPLAN_MAX_RECORDS records")
    fit_tool_mass: bool = Field(False, description="also fit a point mass at the tool point")


class RecordPlotRequest(_In):
    record: RingDownRecordIn


class RecordFitOut(_Out):
    record: str
    frequencies_hz: list[float]
    frequency_sigma_hz: list[float]
    damping_ratios: list[float]
    damping_sigma: list[float]
    residual_rms_m_s2: float
    signal_rms_m_s2: float
    snr_db: float
    matched_mode: list[int] = Field(description="model mode (0-2) of each fitted mode; -1 none")
    model_frequencies_hz: Vec3 = Field(description="the calibrated model's at the pose")
    frequency_error_rel: list[float | None]
    damping_error: list[float | None]
    rms_normalised: float | None = Field(description="the record's residual in sigma")


class CalibrationOut(_Out):
    stiffness_nm_per_rad: Vec3
    stiffness_ci95_nm_per_rad: list[list[float]] = Field(description="[low, high] per joint")
    damping_ratio: float
    damping_ratio_ci95: list[float]
    tool_mass_kg: float | None
    tool_mass_ci95_kg: list[float] | None
    band: BandOut
    condition_number: float | None
    chi2_reduced: float | None
    warnings: list[str] = Field(description="rank deficiency, poorly determined parameters, "
                                            "records or modes the model does not explain")
    records: list[RecordFitOut]


class Identification(_Out):
    fingerprint: str = Field(description="of the calibrated robot file")
    calibration: CalibrationOut
    robot_file: dict[str, Any] = Field(description="the robot file (save it; run the service "
                                                   "with RIVETPLAN_ROBOT_FILE)")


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


def robot_to_dict(robot: RobotModel, robot_file=None) -> dict:
    """GET /v1/robot; robot_file : dynamics.robot_file.RobotFile of `robot` (fingerprint,
    damping, source, band)."""
    links = [{"mass_kg": float(m), "length_m": float(a), "com_m": c.tolist(),
              "inertia_kgm2": i.tolist()}
             for m, a, c, i in zip(robot.masses, robot.lengths, robot.com, robot.inertia,
                                   strict=True)]
    return {"name": robot.name, "n_dof": len(robot.masses), "links": links,
            "stiffness_nm_per_rad": robot.stiffness.tolist(),
            "limits": robot.limits.to_dict(), "gravity_m_s2": robot.gravity,
            "joint_min_rad": robot.joint_min.tolist(), "joint_max_rad": robot.joint_max.tolist(),
            "home_q_rad": robot.home.tolist(),
            "damping_ratio": robot_file.damping_ratio if robot_file else _GUN.damping_ratio,
            "source": robot_file.source if robot_file else "builtin",
            "fingerprint": robot_file.fingerprint if robot_file else "",
            "tool_mass_kg": robot_file.tool_mass_kg if robot_file else None,
            "identified_band": robot_file.band if robot_file else None}


def with_robot_damping(body, damping_ratio: float):
    """`body` (a request with a `gun`) whose gun's damping ratio, when the client left it out,
    is the robot's (the calibrated arm's zeta, RIVETPLAN_ROBOT_FILE)."""
    gun = body.gun
    if "damping_ratio" in gun.model_fields_set or gun.damping_ratio == damping_ratio:
        return body
    return body.model_copy(update={"gun": gun.model_copy(update={"damping_ratio":
                                                                  damping_ratio})})


def to_core_record(model: RingDownRecordIn):
    """The core's RingDownRecord (its validation: RecordError naming the record and field)."""
    from dynamics.ring_down import record_from_dict

    return record_from_dict(model.model_dump())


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
