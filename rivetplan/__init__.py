"""rivetplan: vibration-aware trajectory planning for robotic percussive riveting.

The public Python API. A hole pattern in; the order, the arm configuration per hole, one
validated time-parameterised trajectory with its torques and predicted vibration out::

    import rivetplan

    pattern = rivetplan.read_pattern("examples/flat_panel.json")
    result = rivetplan.plan(pattern, timing="toppra")
    print(result.summary.cycle_time_s, result.order[:5])
    rivetplan.write_trajectory(result, "traj.json", format="joint_trajectory", rate_hz=100)

SI units everywhere (m, rad, s, kg, N, N m); arrays of joints are ordered j1, j2, j3. Every
failure is a typed `RivetplanError` carrying the offending values. The packages underneath
(`dynamics`: the arm; `planner`: holes to trajectory; `app`: the HTTP service) keep their
names; importing `rivetplan` checks that the ones Python finds are rivetplan's own
(`ForeignPackageError` otherwise).
"""

from __future__ import annotations

from rivetplan._install import ForeignDistributionWarning, ForeignPackageError, check_packages

check_packages()

from collections.abc import Callable, Sequence  # noqa: E402 -- after the check, on purpose
from os import PathLike  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from dynamics.errors import (  # noqa: E402
    InfeasibleMotionError,
    InvalidParameterError,
    RivetplanError,
    UnreachableError,
)
from dynamics.impact import Gun  # noqa: E402
from dynamics.robot import Limits, RobotModel, paper_robot  # noqa: E402
from planner.errors import PatternError, PlanTimeoutError, TooLargeError  # noqa: E402
from planner.export import (  # noqa: E402
    EFFORTS,
    FORMATS,
    HoleEvent,
    events_of,
    plan_to_dict,
    write_file,
)
from planner.pattern import Hole, HolePattern, PanelFrame, pattern_from_dict  # noqa: E402
from planner.pattern import read_pattern as _read_pattern  # noqa: E402
from planner.request import PlanOptions, PlanRequest  # noqa: E402
from planner.result import PlannedHole, PlanResult, PlanSummary, Rejection  # noqa: E402
from planner.trajectory import PlanTrajectory, Trajectory  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "EFFORTS",
    "FORMATS",
    "ForeignDistributionWarning",
    "ForeignPackageError",
    "Gun",
    "Hole",
    "HoleEvent",
    "HolePattern",
    "InfeasibleMotionError",
    "InvalidParameterError",
    "Limits",
    "PanelFrame",
    "PatternError",
    "PlanOptions",
    "PlanRequest",
    "PlanResult",
    "PlanSummary",
    "PlanTimeoutError",
    "PlanTrajectory",
    "PlannedHole",
    "Rejection",
    "RivetplanError",
    "RobotModel",
    "TooLargeError",
    "Trajectory",
    "UnreachableError",
    "default_map",
    "paper_robot",
    "plan",
    "plan_to_dict",
    "read_pattern",
    "write_trajectory",
]


def read_pattern(source: str | PathLike | dict, unit: str = "m", *,
                 frame: PanelFrame | None = None, gun: Gun | None = None) -> HolePattern:
    """A `HolePattern` from a file or a dict.

    source : a `.json` file (API.md's HolePattern, SI: it carries its frame and gun), a
        `.csv` file (`id,x,y,z[,nx,ny,nz]` in `unit`, "m" or "mm", with `frame` and `gun`),
        or a dict in the JSON form
    Raises PatternError (content), TooLargeError (over 5000 holes), OSError (no file).
    """
    if isinstance(source, dict):
        return pattern_from_dict(source)
    return _read_pattern(source, unit, frame=frame, gun=gun)


def default_map():
    """The shipped vibration map of `paper_robot()` with the default gun (loaded once)."""
    from dynamics.vibration_map import default_map as _default_map

    return _default_map()


def plan(pattern: HolePattern | dict | str | PathLike, *, robot: RobotModel | None = None,
         limits: Limits | None = None, start_q: Sequence[float] | None = None,
         options: PlanOptions | None = None, vibration_map: Any = "default",
         progress: Callable[[float], None] | None = None, **option_values) -> PlanResult:
    """Plan the riveting of `pattern`: verdicts, order, moves, dwells, one validated trajectory.

    pattern : a HolePattern, a dict in API.md's JSON form, or a `.json`/`.csv` file
    robot : RobotModel, default `paper_robot()`; limits : default the robot's
    start_q : (3,) [rad], default the robot's home
    options : PlanOptions, or its fields as keywords (timing="ocp" | "ruckig" | "toppra",
        ordering="optimize" | "as_given", time_limit_s=60, ...)
    vibration_map : the map that screens IK branches: "default" (the shipped map when
        `robot` is not given, else None), a VibrationMap, or None (every branch by the exact
        response)
    progress : called with the fraction done, 0 to 1
    Returns PlanResult (.order, .holes, .rejected, .summary, .trajectory); raises
    UnreachableError, InfeasibleMotionError, PlanTimeoutError, PatternError.
    """
    own_robot = robot is None
    robot = robot or paper_robot()
    if not isinstance(pattern, HolePattern):
        pattern = read_pattern(pattern)
    if options is not None and option_values:
        raise InvalidParameterError("give options or option keywords, not both",
                                    [{"field": "options", "value": sorted(option_values)}])
    if options is None:
        try:
            options = PlanOptions(**option_values)
        except TypeError as exc:
            raise InvalidParameterError(f"unknown plan option: {exc}",
                                        [{"field": "options",
                                          "value": sorted(option_values)}]) from None
    if isinstance(vibration_map, str):
        if vibration_map != "default":
            raise InvalidParameterError(
                f'vibration_map must be "default", a VibrationMap or None, got '
                f"{vibration_map!r}", [{"field": "vibration_map", "value": vibration_map}])
        vibration_map = default_map() if own_robot else None
    from planner.plan import plan as _plan  # the planner's pool machinery, only when used

    request = PlanRequest.for_robot(robot, pattern, limits, start_q, options)
    return _plan(request, robot, vmap=vibration_map, progress=progress)


def write_trajectory(source: PlanResult | PlanTrajectory | Trajectory, path: str | PathLike,
                     format: str = "json", *, rate_hz: float = 250.0, effort: str = "none",
                     joint_names: Sequence[str] | None = None,
                     frame_id: str = "base_link") -> Path:
    """Write a plan's trajectory to `path` in one of the download formats; returns the path.

    source : a PlanResult (its hole events go with it), a PlanTrajectory, or a sampled
        Trajectory (then `rate_hz` is its own)
    format : "json" (columnar), "csv" or "joint_trajectory" (ROS 2 JointTrajectory as JSON)
    rate_hz : samples per second, 10 to 1000
    effort : joint_trajectory's effort: "none" (empty), "rigid" (tau_rigid) or "total"
        (tau_rigid + the gun's impact torque), [N m]
    joint_names : names of j1..j3 (default j1, j2, j3); frame_id : the header's frame
    """
    events: tuple[HoleEvent, ...] = ()
    if isinstance(source, PlanResult):
        events = events_of(source.holes)
        source = source.trajectory
    traj = source.sample(rate_hz) if isinstance(source, PlanTrajectory) else source
    path = Path(path)
    write_file(traj, format, path, events=events, joint_names=joint_names,
               frame_id=frame_id, effort=effort)
    return path
