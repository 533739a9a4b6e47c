"""`rivetplan advise`: where to put the panel, and what blow rate keeps clear of resonance.

rivetplan advise placement PATTERN [--x LO HI --y LO HI --z LO HI --yaw-deg LO HI]
                                   [--counts NX NY NZ NYAW | --steps SX SY SZ SYAW_DEG]
                                   [--png FILE --axes x z] [--out FILE]
rivetplan advise blow-rate PATTERN [--low-hz 20 --high-hz 40 --n-rates 81] [--png FILE]
                                   [--out FILE]
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from dynamics.robot import paper_robot
from planner.advice.blow_rate import DEFAULT_RATES, RateSweep, advise_blow_rate
from planner.advice.placement import DEFAULT_CONFIRM, advise_placement
from planner.advice.region import AXES, DEFAULT_COUNTS, DEFAULT_HIGH, DEFAULT_LOW, SearchRegion
from planner.pattern import read_pattern


def register(subparsers) -> None:
    parser = subparsers.add_parser("advise", help="advice: panel placement, blow rate")
    sub = parser.add_subparsers(dest="advise_command", required=True)
    p = sub.add_parser("placement", help="rank candidate panel frames (reach, vibration, cycle)")
    p.add_argument("pattern", type=Path, help="hole pattern, .json (API.md) or .csv")
    p.add_argument("--unit", choices=("m", "mm"), default="m", help="CSV position unit")
    for k, axis in enumerate(AXES[:3]):
        p.add_argument(f"--{axis}", type=float, nargs=2, metavar=("LO", "HI"),
                       default=[DEFAULT_LOW[k], DEFAULT_HIGH[k]],
                       help=f"range of the frame's {axis} [m] (default {DEFAULT_LOW[k]:g} "
                            f"{DEFAULT_HIGH[k]:g})")
    p.add_argument("--yaw-deg", type=float, nargs=2, metavar=("LO", "HI"),
                   default=[math.degrees(DEFAULT_LOW[3]), math.degrees(DEFAULT_HIGH[3])],
                   help="range of the frame's yaw [deg] (default -30 30)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--counts", type=int, nargs=4, metavar=("NX", "NY", "NZ", "NYAW"),
                       help=f"values per axis (default {' '.join(map(str, DEFAULT_COUNTS))})")
    group.add_argument("--steps", type=float, nargs=4, metavar=("SX", "SY", "SZ", "SYAW_DEG"),
                       help="grid steps [m, m, m, deg] instead of counts")
    p.add_argument("--confirm", type=int, default=DEFAULT_CONFIRM,
                   help="first candidates confirmed with the exact response (default 5)")
    p.add_argument("--max-candidates", type=int, default=None,
                   help="more candidate frames are refused (default RIVETPLAN_MAX_CANDIDATES, "
                        "5000)")
    p.add_argument("--png", type=Path, help="write the objective's heat map here")
    p.add_argument("--axes", nargs=2, choices=AXES, default=["x", "z"],
                   help="the heat map's axes (default x z)")
    p.add_argument("--out", type=Path, help="write the advice (POST /v1/advice/placement's "
                                            "answer) as JSON here")
    p.set_defaults(run=run_placement)

    b = sub.add_parser("blow-rate", help="peak vibration against the gun's blow rate")
    b.add_argument("pattern", type=Path, help="hole pattern, .json (API.md) or .csv")
    b.add_argument("--unit", choices=("m", "mm"), default="m", help="CSV position unit")
    b.add_argument("--low-hz", type=float, default=20.0, help="default 20 (an assumption)")
    b.add_argument("--high-hz", type=float, default=40.0, help="default 40 (an assumption)")
    b.add_argument("--n-rates", type=int, default=DEFAULT_RATES)
    b.add_argument("--worst", type=int, default=5, help="holes drawn and listed (default 5)")
    b.add_argument("--png", type=Path, help="write peak against rate for the worst holes here")
    b.add_argument("--out", type=Path, help="write the sweep (POST /v1/advice/blow-rate's "
                                            "answer) as JSON here")
    b.set_defaults(run=run_blow_rate)


def _region(args) -> SearchRegion:
    low = (args.x[0], args.y[0], args.z[0], math.radians(args.yaw_deg[0]))
    high = (args.x[1], args.y[1], args.z[1], math.radians(args.yaw_deg[1]))
    if args.steps is not None:
        steps = (*args.steps[:3], math.radians(args.steps[3]))
        return SearchRegion.from_steps(low, high, steps)
    return SearchRegion(low, high, tuple(args.counts or DEFAULT_COUNTS))


def _candidate_line(label: str, c) -> str:
    t, rpy = c.frame.translation, c.frame.rpy
    counts = ", ".join(f"{k} {v}" for k, v in c.holes_per_class.items())
    return (f"{label:<9} x {t[0]:.3f} y {t[1]:.3f} z {t[2]:.3f} m, yaw "
            f"{math.degrees(rpy[2]):6.1f} deg | {counts} | worst {c.worst_peak_m * 1e3:.3f} mm, "
            f"mean {c.mean_peak_m * 1e3:.3f} mm | cycle {c.cycle_estimate_s:.1f} s (blows "
            f"{c.blow_time_s:.1f} + moves {c.move_time_s:.1f}) | J {c.objective:.4f}")


def run_placement(args) -> int:
    from app.config import Settings
    from app.schemas import placement_to_dict
    from dynamics.vibration_map import default_map

    pattern = read_pattern(args.pattern, unit=args.unit)
    region = _region(args)
    limit = args.max_candidates or Settings().max_candidates
    advice = advise_placement(paper_robot(), pattern, region, default_map(),
                              n_confirm=args.confirm, max_candidates=limit)
    print(f"{advice.n_candidates} candidate frames x {advice.n_holes} holes, "
          f"{advice.screening} screening, {advice.timings['total_s']:.2f} s")
    print(f"rule: {advice.rule}")
    print(_candidate_line("best", advice.best))
    print(_candidate_line("current", advice.current))
    print("confirmed (exact response, the plan's ordering):")
    for k, c in enumerate(advice.confirmed):
        print(_candidate_line(f"  {k + 1}", c))
    if args.png:
        from app.advice_plots import placement_png

        args.png.write_bytes(placement_png(advice, *args.axes))
        print(f"wrote {args.png}")
    if args.out:
        args.out.write_text(json.dumps(placement_to_dict(advice), indent=1) + "\n")
    return 0


def run_blow_rate(args) -> int:
    from app.schemas import blow_rate_to_dict
    from dynamics.vibration_map import default_map

    pattern = read_pattern(args.pattern, unit=args.unit)
    sweep = RateSweep(args.low_hz, args.high_hz, args.n_rates)
    a = advise_blow_rate(paper_robot(), pattern, sweep, default_map(), n_worst=args.worst)
    print(f"{len(a.hole_ids)} reachable holes ({len(a.unreachable)} unreachable) x "
          f"{a.rates_hz.size} rates in [{sweep.low_hz:g}, {sweep.high_hz:g}] Hz "
          f"(the range is an assumption unless given), {a.wall_time_s:.2f} s")
    print(f"requested {a.requested_hz:g} Hz: worst peak {a.requested_worst_m * 1e3:.3f} mm")
    print(f"best {a.best_hz:.3f} Hz: worst peak {a.best_worst_m * 1e3:.3f} mm (gain "
          f"{a.gain_m * 1e3:.3f} mm, {100 * a.gain_ratio:.1f} %)")
    low = (a.margin_requested.margin < a.margin_warning).sum()
    print(f"resonance margin below {100 * a.margin_warning:g} %: {low} holes at the requested "
          f"rate, {(a.margin_best.margin < a.margin_warning).sum()} at the best")
    print("worst holes at the requested rate:")
    for i in a.worst_holes:
        m = a.margin_requested
        print(f"  {a.hole_ids[i]:<10} {a.requested_peaks_m[i] * 1e3:.3f} mm -> "
              f"{a.best_peaks_m[i] * 1e3:.3f} mm; modes "
              f"{', '.join(f'{f:.1f}' for f in a.natural_frequencies_hz[i])} Hz; margin "
              f"{100 * m.margin[i]:.1f} % ({m.harmonic[i]} x {a.requested_hz:g} Hz vs mode "
              f"{m.mode[i] + 1})")
    if args.png:
        from app.advice_plots import blow_rate_png

        args.png.write_bytes(blow_rate_png(a))
        print(f"wrote {args.png}")
    if args.out:
        args.out.write_text(json.dumps(blow_rate_to_dict(a), indent=1) + "\n")
    return 0
