"""`rivetplan map`: build, describe, picture and interpret the vibration map.

rivetplan map build --step-deg 10 [gun options] [--robot robot.json] --out FILE
rivetplan map info FILE
rivetplan map slice --theta1-deg 90 --quantity peak_tip_deflection --out slice.png
rivetplan map findings [--region-png FILE] [--region-step-m 0.05]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from dynamics.findings import format_findings, paper_findings
from dynamics.impact import Gun
from dynamics.robot_file import builtin_robot, map_fingerprint, read_robot_file
from dynamics.vibration_map import (
    DEFAULT_STEP_DEG,
    FIELDS,
    MapGrid,
    VibrationMap,
    build_map,
    default_map,
)

GUN_OPTIONS = (  # (flag, Gun field, type, help)
    ("--force-n", "force_n", float, "peak force of each blow [N] (default 1300)"),
    ("--frequency-hz", "frequency_hz", float, "blow rate [Hz] (default 30)"),
    ("--blows", "blows", int, "blows per rivet (default 20)"),
    ("--pulse-width-s", "pulse_width_s", float, "half-sine pulse width [s] (default 0.002)"),
    ("--damping-ratio", "damping_ratio", float, "modal damping ratio (default 0.02)"),
)


def register(subparsers) -> None:
    parser = subparsers.add_parser("map", help="the vibration map: build, info, slice, findings")
    sub = parser.add_subparsers(dest="map_command", required=True)

    build = sub.add_parser("build", help="search the workspace and write a map file")
    build.add_argument(
        "--step-deg",
        type=float,
        default=DEFAULT_STEP_DEG,
        help="grid step of every joint [deg], dividing 360 (default 10)",
    )
    for flag, _, kind, text in GUN_OPTIONS:
        build.add_argument(flag, type=kind, default=None, help=text)
    build.add_argument(
        "--direction",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="unit push direction in the base frame (default 1 0 0)",
    )
    build.add_argument(
        "--workers", type=int, default=None, help="processes (default: every core for large grids)"
    )
    build.add_argument("--robot", type=Path, default=None,
                       help="robot file (e.g. from `rivetplan identify`); its damping ratio is "
                            "the gun's unless --damping-ratio is given (default: the paper's "
                            "robot)")
    build.add_argument("--no-progress", action="store_true", help="no progress bar")
    build.add_argument("--out", type=Path, required=True, help="map file to write (.npz)")
    build.set_defaults(run=run_build)

    info = sub.add_parser("info", help="what a map file holds")
    info.add_argument("file", type=Path)
    info.set_defaults(run=run_info)

    slice_ = sub.add_parser("slice", help="heat map of one quantity at a fixed theta1 (PNG)")
    slice_.add_argument("--theta1-deg", type=float, required=True, help="joint-1 angle [deg]")
    slice_.add_argument("--quantity", choices=tuple(FIELDS), default="peak_tip_deflection")
    slice_.add_argument("--map", type=Path, default=None, help="map file (default: shipped)")
    slice_.add_argument("--out", type=Path, required=True, help="PNG file to write")
    slice_.set_defaults(run=run_slice)

    findings = sub.add_parser("findings", help="the paper's findings, checked on the map")
    findings.add_argument("--map", type=Path, default=None, help="map file (default: shipped)")
    findings.add_argument("--moves", type=int, default=20, help="moves for finding (i)")
    findings.add_argument("--seed", type=int, default=0)
    findings.add_argument("--region-step-m", type=float, default=0.05,
                          help="grid step of the suitable-region search [m] (default 0.05)")
    findings.add_argument("--region-png", type=Path, default=None,
                          help="draw the suitable region (x-z and x-y sections) to this PNG")
    findings.set_defaults(run=run_findings)


class ProgressBar:
    """A one-line text progress bar with the elapsed time, on a stream (stderr)."""

    def __init__(self, stream=None, width: int = 30, every_s: float = 0.1):
        self.stream = stream or sys.stderr
        self.width = width
        self.every_s = every_s
        self.start = time.perf_counter()
        self.last = -1.0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if done < total and now - self.last < self.every_s:
            return
        self.last = now
        frac = done / total if total else 1.0
        bar = "#" * int(round(self.width * frac))
        self.stream.write(
            f"\r[{bar:<{self.width}}] {100 * frac:5.1f}%  {done}/{total} poses  "
            f"{now - self.start:6.2f} s"
        )
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def _gun(args, damping_ratio: float | None = None) -> Gun:
    given = {field: getattr(args, field) for _, field, _, _ in GUN_OPTIONS}
    given = {k: v for k, v in given.items() if v is not None}
    if damping_ratio is not None:
        given.setdefault("damping_ratio", damping_ratio)
    if args.direction is not None:
        given["direction"] = np.array(args.direction)
    return Gun(**given)


def _load(path: Path | None) -> VibrationMap:
    return default_map() if path is None else VibrationMap.load(path)


def run_build(args) -> int:
    grid = MapGrid.from_step_deg(args.step_deg)
    rf = builtin_robot() if args.robot is None else read_robot_file(args.robot)
    gun = _gun(args, rf.damping_ratio)
    bar = None if args.no_progress else ProgressBar()
    start = time.perf_counter()
    vmap = build_map(rf.robot, gun, grid, workers=args.workers, progress=bar)
    if bar is not None:
        bar.close()
    vmap.save(args.out)
    elapsed = time.perf_counter() - start
    print(
        f"built {grid.n_poses} poses ({' x '.join(map(str, grid.counts))}, step "
        f"{args.step_deg:g} deg) in {vmap.build_seconds:.2f} s; wrote {args.out} "
        f"({args.out.stat().st_size / 1e6:.2f} MB) after {elapsed:.2f} s; robot "
        f"{rf.robot.name}, fingerprint {map_fingerprint(args.out)}"
    )
    return 0


def run_info(args) -> int:
    vmap = VibrationMap.load(args.file)
    meta = vmap.metadata
    g = meta["gun"]
    r = meta["robot"]
    print(f"file:      {args.file} ({args.file.stat().st_size / 1e6:.2f} MB)")
    print(f"format:    rivetplan.vibration_map, version {vmap.format_version}")
    print(
        f"software:  rivetplan {vmap.software_version}, built {vmap.built_at} "
        f"in {vmap.build_seconds:.2f} s"
    )
    print(
        f"robot:     {r['name']}: masses {r['masses']} kg, lengths {r['lengths']} m, "
        f"stiffness {r['stiffness']} N m/rad"
    )
    print(f"fingerprint: {map_fingerprint(args.file)} (robot dynamics and damping ratio)")
    print(
        f"gun:       {g['force_n']:g} N along {meta['push_direction']} "
        f"(direction {'given' if g['direction'] is not None else 'default'}), "
        f"{g['blows']} blows at {g['frequency_hz']:g} Hz, {g['pulse_width_s']:g} s pulses, "
        f"damping ratio {g['damping_ratio']:g}"
    )
    counts = vmap.grid.counts
    print(
        f"grid:      {' x '.join(map(str, counts))} = {vmap.grid.n_poses} poses, step "
        f"{' / '.join(f'{s:g}' for s in vmap.grid.step_deg)} deg, over [0, 360) deg"
    )
    stats = vmap.statistics()
    print("statistics over the grid poses (percentiles):")
    print(f"  {'quantity':<22}{'unit':>6}" + "".join(f"{p:>10g}%" for p in stats.percentiles))
    for name, (_, _, unit, _) in FIELDS.items():
        row = "".join(f"{v:>11.4g}" for v in stats.values[name])
        print(f"  {name:<22}{unit:>6}{row}")
    return 0


def run_slice(args) -> int:
    from app.plots import map_slice_png

    png = map_slice_png(_load(args.map), args.theta1_deg, args.quantity)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(png)
    print(f"wrote {args.out}: {args.quantity} at theta1 = {args.theta1_deg:g} deg")
    return 0


def run_findings(args) -> int:
    from planner.advice.workspace import suitable_region

    vmap = _load(args.map)
    print(format_findings(paper_findings(vmap, n_moves=args.moves, seed=args.seed)))
    region = suitable_region(builtin_robot().robot, vmap, step_m=args.region_step_m)
    print(region_text(region))
    if args.region_png is not None:
        from app.advice_plots import region_png

        args.region_png.parent.mkdir(parents=True, exist_ok=True)
        args.region_png.write_bytes(region_png(region))
        print(f"wrote {args.region_png}: x-z section at y = 0, x-y section at z = 0")
    return 0


def region_text(region) -> str:
    """The suitable region's extent, in words and numbers (finding (iv))."""
    ext = region.extent()
    box = ext["bounding_box_m"]
    lines = [
        "(iv) Suitable region for riveting (the paper's aim): tool points of the front "
        f"workspace (base frame, x >= 0, {region.step_m:g} m grid), default gun pushing along "
        "+x (normals along x), best IK branch by the exact response:",
        f"     {ext['n_suitable']} of {ext['n_reachable']} reachable points are suitable "
        f"({100 * ext['share_of_reachable']:.1f} %), {ext['volume_m3']:.3f} m^3; "
        + ", ".join(f"{k} {v}" for k, v in ext["counts"].items()),
    ]
    if box is not None:
        lines.append("     extent: " + ", ".join(f"{a} [{lo:+.2f}, {hi:+.2f}] m"
                                                 for a, (lo, hi) in box.items()))
        for axis, value in (("y", 0.0), ("z", 0.0)):
            h, v, cls, at = region.section(axis, value)
            other = "z" if axis == "y" else "y"
            ok = cls == 0
            if ok.any():
                xs, vs = h[np.nonzero(ok)[0]], v[np.nonzero(ok)[1]]
                lines.append(f"     section {axis} = {at:+.2f} m: suitable x [{xs.min():+.2f}, "
                             f"{xs.max():+.2f}] m, {other} [{vs.min():+.2f}, {vs.max():+.2f}] m, "
                             f"{int(ok.sum())} of {int((cls != 3).sum())} reachable points")
    return "\n".join(lines)
