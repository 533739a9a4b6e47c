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
from dataclasses import asdict
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from dynamics.impact import Gun as CoreGun
from dynamics.kinematics import BRANCHES
from dynamics.robot import Limits as CoreLimits
from dynamics.robot import RobotModel
from planner.advice.blow_rate import MAX_RATES
from planner.advice.blow_rate import RateSweep as CoreRateSweep
from planner.advice.placement import PlacementWeights as CorePlacementWeights
from planner.advice.region import RegionError as CoreRegionError
from planner.advice.region import SearchRegion as CoreSearchRegion
from planner.band import Band as CoreBand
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


# a character that is not whitespace to Python's str.strip(), spelled the same for JSON Schema's
# (ECMA 262) regular expressions and Python's: \S differs between them (\x85, \x1c-\x1f)
NOT_BLANK = (r"[^\t-\r\x1c-\x20\x85\xa0\u1680\u2000-\u200a\u2028\u2029\u202f\u205f"
             r"\u3000]")
PositiveVec3 = Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=3, max_length=3)]
Vec4 = Annotated[list[float], Field(min_length=4, max_length=4)]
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
                                 description="half-sine width [s], below 1 / frequency_hz")
    damping_ratio: float = Field(_GUN.damping_ratio, ge=0.0, lt=1.0,
                                 description="modal damping ratio")


class Hole(_In):
    id: Text = Field(min_length=1, max_length=MAX_ID_CHARS, pattern=NOT_BLANK,
                     description="unique within the pattern, not blank")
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


class RobustBand(_In):
    """Fields left out come from the robot's identification when the service runs an
    identified robot file (RIVETPLAN_ROBOT_FILE), else from the defaults +-5 %, 0.015-0.03."""

    stiffness_rel: Annotated[float, Field(ge=0.0, lt=0.9)] | Annotated[
        list[Annotated[float, Field(ge=0.0, lt=0.9)]], Field(min_length=3, max_length=3)
    ] | None = Field(None, description="each joint's stiffness within (1 +- this) of the "
                                       "model's: one value, or one per joint")
    zeta_min: float | None = Field(None, ge=0.0, lt=1.0, description="lowest modal damping "
                                                                       "ratio")
    zeta_max: float | None = Field(None, ge=0.0, lt=1.0, description="highest modal damping "
                                                                       "ratio")

    def to_core(self, identified: dict | None) -> CoreBand:
        base = CoreBand() if identified is None else CoreBand.from_identification(identified)
        given = {k: v for k, v in self.model_dump().items() if v is not None}
        return CoreBand(**{**asdict(base), **given})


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
    robust: RobustBand | None = Field(None, description="an uncertainty band of the arm: the "
                                      "ocp timing plans every move for the band's edge models "
                                      "too (the robust OCP), and each hole fires when the "
                                      "band's worst case (its corners) is below the tolerance")
    cancel_ringing: bool = Field(_OPTIONS.cancel_ringing,
                                 description="each move starts in the ringing the last rivet "
                                             "left and cancels it on the way (ocp); false: "
                                             "moves planned from rest, the ringing waited out")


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
    riveting_time_s: float = Field(description="the blow trains [s]")
    settling_time_s: float = Field(description="waiting at the holes for the vibration to "
                                   "settle before the first blow [s]; cycle_time_s = "
                                   "motion_time_s + settling_time_s + riveting_time_s")
    max_abs_torque_nm: Vec3 = Field(description="of tau_total (rigid + impact)")
    max_abs_rigid_torque_nm: Vec3 = Field(description="of tau_rigid, held to the limits")
    max_tip_deflection_m: float
    max_residual_vibration_m: float
    solve_time_s: float
    warnings: list[str] = Field(default_factory=list,
                                description="e.g. holes whose resonance margin (the blow rate "
                                            "and its harmonics against the natural "
                                            "frequencies) is below 5 %")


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


class PlanSeries(_Out):
    """GET /v1/plans/{id}/series: the channels over a window, at most `points` rows."""

    t_start_s: float = Field(description="the window's start [s]")
    t_end_s: float = Field(description="the window's end [s]")
    rate_hz: float = Field(description="the rate the plan was sampled at before reduction "
                                       "[Hz]: min(1000, 100000 / duration)")
    reduced: bool = Field(description="true: a min/max envelope (two rows per bucket, each "
                                      "column's minimum and maximum in time order)")
    t: list[float] = Field(description="[s]")
    q: list[Vec3] = Field(description="[rad]")
    qd: list[Vec3] = Field(description="[rad/s]")
    tau_rigid: list[Vec3] = Field(description="M qdd + H + G [N m]")
    tau_gravity: list[Vec3] = Field(description="G [N m]")
    tau_impact: list[Vec3] = Field(description="J^T e F [N m]")
    tau_total: list[Vec3] = Field(description="[N m]")
    deflection: list[Vec3] = Field(description="the joints' deflection [rad]")
    tip_deflection_m: list[float] = Field(description="|J deflection| [m]")
    phase: list[Literal[PHASES]]  # type: ignore[valid-type]
    hole: list[int] = Field(description="index into the order, or -1")


class PlanArm(_Out):
    """GET /v1/plans/{id}/arm: the arm at evenly spaced times, and the holes, base frame."""

    duration_s: float
    t: list[float] = Field(description="[s]")
    q: list[Vec3] = Field(description="[rad]")
    points_m: list[Annotated[list[Vec3], Field(min_length=4, max_length=4)]] = Field(
        description="per frame: joint 1, 2, 3 origins and the tool point, base frame [m]")
    hole_ids: list[str] = Field(description="the request's holes, in request order")
    hole_positions_m: list[Vec3] = Field(description="base frame [m]")


class MapSliceData(_Out):
    """GET /v1/maps/default/slice: one field of the map at theta1, as numbers."""

    name: str
    unit: str = Field(description="SI unit of `values`")
    label: str
    theta1_deg: float
    theta1_grid_deg: list[float] = Field(description="the map's grid angles of joint 1 [deg]")
    theta2_deg: list[float] = Field(description="x axis [deg]")
    theta3_deg: list[float] = Field(description="y axis [deg]")
    values: list[list[float]] = Field(description="rows theta3, columns theta2, in `unit`")
    percentile_90: float = Field(description="the map-wide 90th percentile, in `unit`")
    percentile_99: float = Field(description="the map-wide 99th percentile, in `unit`")


class ExampleItem(_Out):
    name: str = Field(description="GET /v1/examples/{name} gives its HolePattern")
    n_holes: int


class ServiceInfo(_Out):
    """GET /v1/service: what a client needs to know before it POSTs."""

    version: str
    auth_required: bool = Field(description="true: POSTs need Authorization: Bearer <key>")
    max_body_bytes: int
    max_holes: int
    background_above_holes: int = Field(description="larger plans answer 202")
    time_limit_s: float
    timings: list[str] = Field(description="the timing backends")
    csv_units: list[str] = Field(description="units of POST /v1/patterns/csv")
    gun_defaults: Gun = Field(description="the gun a request gets when it names none")


class ExampleList(_Out):
    examples: list[ExampleItem]


# -- conversions -------------------------------------------------------------------------------
def to_core_gun(model: Gun) -> CoreGun:
    return CoreGun(**model.model_dump())


def to_core_pattern(model: HolePattern, max_holes: int) -> CoreHolePattern:
    """The core's pattern (its validation: PatternError, TooLargeError)."""
    return pattern_from_dict(model.model_dump(include={"holes", "frame", "gun"}), max_holes)


def to_core_plan_request(model: PlanRequest, robot: RobotModel, max_holes: int,
                         max_time_limit_s: float, band: dict | None = None,
                         budget: Budget | None = None) -> CorePlanRequest:
    """The core's plan request; limits and start pose default to the robot's, the time limit
    is capped to the service's; `band` is the robot's identified band (the default of the
    robust option), if any."""
    pattern = to_core_pattern(model, max_holes)
    given = model.limits.model_dump()
    limits = CoreLimits(**{k: robot.limits.to_dict()[k] if v is None else v
                           for k, v in given.items()})
    options = model.options.model_dump()
    options["time_limit_s"] = min(options["time_limit_s"], max_time_limit_s)
    robust = model.options.robust
    options["robust"] = None if robust is None else robust.to_core(band)
    return CorePlanRequest.for_robot(robot, pattern, limits, model.start_q,
                                     CorePlanOptions(**options), budget)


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


# -- advice (POST /v1/advice/placement, POST /v1/advice/blow-rate) ----------------------------
_REGION = CoreSearchRegion()
_WEIGHTS = CorePlacementWeights()
_SWEEP = CoreRateSweep()
Range = Annotated[list[float], Field(min_length=2, max_length=2)]


class Region(_In):
    """Ranges [low, high] of the candidate panel frame's translation (base frame, [m]) and yaw
    ([rad], rpy[2]); the pattern's roll and pitch are kept. `counts` values per axis (x, y, z,
    yaw), or `steps` ([m, m, m, rad]) instead. Defaults: the arm's front reach."""

    x: Range = Field(default_factory=lambda: [_REGION.low[0], _REGION.high[0]],
                     description="[m]")
    y: Range = Field(default_factory=lambda: [_REGION.low[1], _REGION.high[1]],
                     description="[m]")
    z: Range = Field(default_factory=lambda: [_REGION.low[2], _REGION.high[2]],
                     description="[m]")
    yaw: Range = Field(default_factory=lambda: [_REGION.low[3], _REGION.high[3]],
                       description="[rad]")
    counts: Annotated[list[int], Field(min_length=4, max_length=4)] | None = Field(
        None, description=f"values per axis x, y, z, yaw; default {list(_REGION.counts)} "
                          "unless steps are given")
    steps: Vec4 | None = Field(None, description="grid step per axis [m, m, m, rad] "
                                                 "(instead of counts)")


class PlacementWeights(_In):
    mean_peak: float = Field(_WEIGHTS.mean_peak, description="weight of mean peak / suitable "
                                                             "limit")
    worst_peak: float = Field(_WEIGHTS.worst_peak, description="weight of worst peak / "
                                                               "unsuitable limit")
    cycle: float = Field(_WEIGHTS.cycle, description="weight of cycle estimate / blow trains")


class PlacementRequest(HolePattern):
    """A pattern (its frame is the starting guess, judged too) and the region to search."""

    region: Region = Field(default_factory=Region)
    weights: PlacementWeights = Field(default_factory=PlacementWeights)
    limits: Limits = Field(default_factory=Limits)
    start_q: Vec3 | None = Field(None, description="[rad]; null: the robot's home")
    n_confirm: int = Field(5, ge=1, le=50, description="first candidates confirmed with the "
                                                       "exact response and the plan's ordering")
    n_ranked: int = Field(10, ge=1, le=100, description="screening rows returned")


class RateRange(_In):
    low_hz: float = Field(_SWEEP.low_hz, description="[Hz]; default 20 Hz, an assumption")
    high_hz: float = Field(_SWEEP.high_hz, description="[Hz]; default 40 Hz, an assumption")
    n_rates: int = Field(_SWEEP.n_rates, description=f"rates swept, 3 to {MAX_RATES}")


class BlowRateRequest(HolePattern):
    """A pattern; its gun's frequency_hz is the requested rate."""

    rates: RateRange = Field(default_factory=RateRange)
    n_worst: int = Field(5, ge=1, le=50, description="holes whose curves are returned")


class FrameOut(_Out):
    translation: Vec3 = Field(description="[m]")
    rpy: Vec3 = Field(description="[rad]")


class CandidateOut(_Out):
    frame: FrameOut
    index: int = Field(description="row of the region's grid (C order over x, y, z, yaw); -1 "
                                   "for the pattern's own frame")
    holes_per_class: dict[str, int]
    worst_peak_tip_deflection_m: float | None
    mean_peak_tip_deflection_m: float | None
    n_riveted: int = Field(description="reachable and not unsuitable")
    blow_time_s: float
    move_time_s: float
    cycle_estimate_s: float | None = Field(description="blow trains + ordered move times "
                                                       "(+ settle_time_s when confirmed) [s]")
    objective: float | None
    confirmed: bool = Field(description="exact response and the plan's ordering")
    settle_time_s: float | None = Field(description="firing waits [s]: the ringing each rivet "
                                                    "leaves, decaying through the next move; "
                                                    "null for screening rows")


class RegionOut(_Out):
    low: Vec4
    high: Vec4
    counts: Annotated[list[int], Field(min_length=4, max_length=4)]


class PlacementAdvice(_Out):
    rule: str
    region: RegionOut
    weights: PlacementWeights
    thresholds: dict[str, float] = Field(description="class thresholds [m]")
    n_candidates: int
    n_holes: int
    screening: Literal["map", "exact"]
    best: CandidateOut
    current: CandidateOut = Field(description="the pattern's own frame")
    confirmed: list[CandidateOut]
    ranked: list[CandidateOut] = Field(description="the screening's first candidates")
    timings_s: dict[str, float]


class HoleRate(_Out):
    id: str
    branch: Branch
    natural_frequencies_hz: Vec3
    peak_tip_deflection_m: float = Field(description="at the requested rate")
    best_rate_peak_tip_deflection_m: float
    resonance_margin: float = Field(description="at the requested rate, dimensionless")
    best_rate_resonance_margin: float
    nearest_mode: int = Field(description="1, 2 or 3")
    nearest_harmonic: int


class HoleCurve(_Out):
    id: str
    peak_tip_deflection_m: list[float] = Field(description="at each rate of rates_hz")


class BlowRateAdvice(_Out):
    rates_hz: list[float]
    worst_peak_tip_deflection_m: list[float] = Field(description="the pattern's, at each rate")
    requested_hz: float
    requested_worst_m: float
    best_hz: float
    best_worst_m: float
    gain_m: float
    gain_ratio: float
    margin_warning: float
    unreachable: list[str]
    holes: list[HoleRate]
    worst_holes: list[HoleCurve]
    wall_time_s: float


def to_core_region(model: Region) -> CoreSearchRegion:
    low = (model.x[0], model.y[0], model.z[0], model.yaw[0])
    high = (model.x[1], model.y[1], model.z[1], model.yaw[1])
    if model.counts is not None and model.steps is not None:
        raise CoreRegionError("give counts or steps, not both",
                              [{"field": "region", "counts": model.counts,
                                "steps": model.steps}])
    if model.steps is not None:
        return CoreSearchRegion.from_steps(low, high, model.steps)
    return CoreSearchRegion(low, high, tuple(model.counts or _REGION.counts))


def to_core_limits(model: Limits, robot: RobotModel) -> CoreLimits:
    return CoreLimits(**{k: robot.limits.to_dict()[k] if v is None else v
                         for k, v in model.model_dump().items()})


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def candidate_to_dict(c) -> dict:
    d = c.to_dict()
    for k in ("worst_peak_tip_deflection_m", "mean_peak_tip_deflection_m", "objective",
              "cycle_estimate_s", "settle_time_s"):
        d[k] = _num(d[k])
    return d


def placement_to_dict(a) -> dict:
    th = a.thresholds
    return {"rule": a.rule, "region": a.region.to_dict(), "weights": a.weights.to_dict(),
            "thresholds": {"suitable_max_m": th.suitable_max_m,
                           "unsuitable_above_m": th.unsuitable_above_m},
            "n_candidates": a.n_candidates, "n_holes": a.n_holes, "screening": a.screening,
            "best": candidate_to_dict(a.best), "current": candidate_to_dict(a.current),
            "confirmed": [candidate_to_dict(c) for c in a.confirmed],
            "ranked": [candidate_to_dict(c) for c in a.ranked],
            "timings_s": dict(a.timings)}


def blow_rate_to_dict(a) -> dict:
    mr, mb = a.margin_requested, a.margin_best
    holes = [{"id": hid, "branch": a.branches[i],
              "natural_frequencies_hz": a.natural_frequencies_hz[i].tolist(),
              "peak_tip_deflection_m": float(a.requested_peaks_m[i]),
              "best_rate_peak_tip_deflection_m": float(a.best_peaks_m[i]),
              "resonance_margin": float(mr.margin[i]),
              "best_rate_resonance_margin": float(mb.margin[i]),
              "nearest_mode": int(mr.mode[i]) + 1, "nearest_harmonic": int(mr.harmonic[i])}
             for i, hid in enumerate(a.hole_ids)]
    curves = [{"id": a.hole_ids[i], "peak_tip_deflection_m": a.peaks_m[:, i].tolist()}
              for i in a.worst_holes]
    return {"rates_hz": a.rates_hz.tolist(), "worst_peak_tip_deflection_m": a.worst_m.tolist(),
            "requested_hz": a.requested_hz, "requested_worst_m": a.requested_worst_m,
            "best_hz": a.best_hz, "best_worst_m": a.best_worst_m, "gain_m": a.gain_m,
            "gain_ratio": a.gain_ratio, "margin_warning": a.margin_warning,
            "unreachable": list(a.unreachable), "holes": holes, "worst_holes": curves,
            "wall_time_s": a.wall_time_s}


def map_slice_to_dict(vmap, theta1_deg: float, quantity: str) -> dict:
    """One field of `vmap` at theta1 [deg], rows theta3 and columns theta2 (as slice.png)."""
    sl = vmap.slice(math.radians(theta1_deg), quantity)
    stats = vmap.statistics((90.0, 99.0))
    return {"name": sl.name, "unit": sl.unit, "label": sl.label, "theta1_deg": theta1_deg,
            "theta1_grid_deg": [math.degrees(a) for a in vmap.grid.angles(0)],
            "theta2_deg": [math.degrees(a) for a in sl.theta2],
            "theta3_deg": [math.degrees(a) for a in sl.theta3],
            "values": sl.values.T.tolist(),
            "percentile_90": stats.value(quantity, 90.0),
            "percentile_99": stats.value(quantity, 99.0)}
