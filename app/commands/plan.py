"""`rivetplan plan PATTERN`: plan a hole pattern, print a one-screen summary, write the files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from dynamics.robot import paper_robot
from planner.pattern import read_pattern
from planner.plan import plan
from planner.request import TIMINGS, PlanOptions, PlanRequest


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan a hole pattern (JSON or CSV) for the default robot")
    p.add_argument("pattern", type=Path, help="hole pattern, .json (API.md) or .csv")
    p.add_argument("--unit", choices=("m", "mm"), default="m", help="CSV position unit")
    p.add_argument("--out", type=Path, help="write the plan (API.md's Plan) as JSON here")
    p.add_argument("--trajectory", type=Path, help="write the sampled trajectory here")
    p.add_argument("--format", choices=("json", "csv", "joint_trajectory"), default="json")
    p.add_argument("--rate-hz", type=float, default=250.0, help="trajectory rate, 10 to 1000")
    p.add_argument("--timing", choices=TIMINGS, default="ocp")
    p.add_argument("--ordering", choices=("optimize", "as_given"), default="optimize")
    p.add_argument("--return-to-start", action="store_true")
    p.add_argument("--keep-unsuitable", action="store_true", help="plan unsuitable holes too")
    p.set_defaults(run=run)


class _Bar:
    """A progress bar on stderr for large patterns (nothing when stderr is not a terminal)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()

    def __call__(self, fraction: float) -> None:
        if self.enabled:
            n = int(40 * fraction)
            print(
                f"\r[{'#' * n}{'.' * (40 - n)}] {100 * fraction:5.1f} %",
                end="",
                file=sys.stderr,
                flush=True,
            )
            if fraction >= 1.0:
                print(file=sys.stderr)


def run(args) -> int:
    from dynamics.vibration_map import default_map
    from planner.export import events_of, plan_to_dict, write_file

    robot = paper_robot()
    pattern = read_pattern(args.pattern, unit=args.unit)
    options = PlanOptions(
        timing=args.timing,
        ordering=args.ordering,
        return_to_start=args.return_to_start,
        reject_unsuitable=not args.keep_unsuitable,
    )
    request = PlanRequest.for_robot(robot, pattern, options=options)
    result = plan(request, robot, vmap=default_map(), progress=_Bar(len(pattern) >= 50))
    if args.out:
        args.out.write_text(json.dumps(plan_to_dict(result), indent=1) + "\n")
    if args.trajectory:
        write_file(result.trajectory.sample(args.rate_hz), args.format, args.trajectory,
                   events=events_of(result.holes))
    print(summary_text(result))
    return 0


def summary_text(result) -> str:
    """The one-screen summary of a plan."""
    s = result.summary
    lim = result.request.limits
    settling = s.settling_time_s
    lines = [
        f"planned {s.n_planned} of {s.n_holes} holes ({s.n_rejected} rejected), "
        f"timing {result.request.options.timing}",
        f"cycle time {s.cycle_time_s:.2f} s: moving {s.motion_time_s:.2f} s, riveting "
        f"{s.riveting_time_s:.2f} s, settling {settling:.2f} s",
        f"worst vibration: peak tip deflection {s.max_tip_deflection_m * 1e3:.3f} mm while "
        f"riveting, residual {s.max_residual_vibration_m * 1e3:.3f} mm on arrival",
        "worst rigid-body torque against its limit: "
        + ", ".join(
            f"j{j + 1} {s.max_abs_rigid_torque_nm[j]:.1f}/{lim.torque[j]:.0f} N m" for j in range(3)
        ),
        "worst total torque (with the impact J^T e F): "
        + ", ".join(f"j{j + 1} {s.max_abs_torque_nm[j]:.1f} N m" for j in range(3)),
        f"solved in {s.solve_time_s:.2f} s",
    ]
    lines += [f"warning: {w}" for w in s.warnings]
    if result.rejected:
        lines.append("rejected:")
        for r in result.rejected[:20]:
            lines.append(f"  {r.id} ({r.cls}): {r.reason}")
        if len(result.rejected) > 20:
            lines.append(f"  ... and {len(result.rejected) - 20} more")
    return "\n".join(lines)
