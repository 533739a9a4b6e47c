"""`rivetplan identify`: the arm's stiffness and damping from ring-down records.

rivetplan identify RECORD... --out robot.json [--base robot.json] [--tool-mass] [--plots DIR]
rivetplan identify simulate --truth truth.json --out-dir DIR [--poses acceptance | --pose Q Q Q]
    [--excitation blows|tap] [--snr-db 30] [--rate-hz 1000] [--duration-s 2] [--seed 0]
    [--format json|csv]
rivetplan identify truth --stiffness K1 K2 K3 --damping-ratio Z [--tool-mass M] --out truth.json
rivetplan identify plot RECORD --out record.png [--robot robot.json]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dynamics.identify import calibrate, with_tool_mass
from dynamics.identify_poses import ACCEPTANCE_POSES, DIRECTION, pose_conditioning
from dynamics.impact import Gun
from dynamics.modal_fit import fit_record
from dynamics.ring_down import Excitation, read_record, simulate_record
from dynamics.robot_file import (
    RobotFile,
    builtin_robot,
    read_robot_file,
    robot_file_from_calibration,
    write_robot_file,
)

SUBCOMMANDS = ("simulate", "truth", "plot")


def register(sub) -> None:
    p = sub.add_parser("identify", add_help=False,
                       help="identify stiffness and damping from ring-down records "
                            "(also: identify simulate | truth | plot; --help for each)")
    p.add_argument("argv", nargs=argparse.REMAINDER)
    p.set_defaults(run=run)


def _fit_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rivetplan identify",
                                description="Fit every record's modes and calibrate the arm "
                                            "(stiffness per joint, zeta, optionally a tool "
                                            "mass); write a robot file.")
    p.add_argument("records", nargs="+", type=Path, help="ring-down records (.json or .csv)")
    p.add_argument("--out", type=Path, required=True, help="robot file to write (.json)")
    p.add_argument("--base", type=Path, default=None,
                   help="robot file giving all but the stiffness (default: the paper's robot)")
    p.add_argument("--tool-mass", action="store_true", help="also fit a point mass at the tip")
    p.add_argument("--plots", type=Path, default=None, help="write one PNG per record here")
    return p


def _simulate_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rivetplan identify simulate",
                                description="Write ring-down records simulated from a truth.")
    p.add_argument("--truth", type=Path, default=None,
                   help="robot file taken as the truth (default: the paper's robot)")
    p.add_argument("--out-dir", type=Path, required=True)
    p.add_argument("--poses", choices=("acceptance",), default="acceptance",
                   help="the 8 poses chosen to separate the parameters (default)")
    p.add_argument("--pose", type=float, nargs=3, action="append", metavar=("Q1", "Q2", "Q3"),
                   help="a pose [deg] instead (repeat for several)")
    p.add_argument("--direction", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="unit gun (or tap) direction, base frame (default (1, 0, -1)/sqrt 2)")
    p.add_argument("--excitation", choices=("blows", "tap"), default="blows")
    p.add_argument("--snr-db", type=float, default=30.0)
    p.add_argument("--rate-hz", type=float, default=1000.0)
    p.add_argument("--duration-s", type=float, default=2.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--format", choices=("json", "csv"), default="json")
    return p


def _truth_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rivetplan identify truth",
                                description="Write a robot file: the paper's robot with other "
                                            "stiffness, damping and tool mass (a truth to "
                                            "simulate from).")
    p.add_argument("--stiffness", type=float, nargs=3, required=True, metavar=("K1", "K2", "K3"),
                   help="[N m/rad]")
    p.add_argument("--damping-ratio", type=float, default=0.02)
    p.add_argument("--tool-mass", type=float, default=0.0, help="[kg] at the tool point")
    p.add_argument("--out", type=Path, required=True)
    return p


def _plot_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rivetplan identify plot",
                                description="PNG of a record's spectrum, fitted modes and the "
                                            "model's modes (Klipper-style).")
    p.add_argument("record", type=Path)
    p.add_argument("--robot", type=Path, default=None, help="robot file of the model's modes")
    p.add_argument("--out", type=Path, required=True)
    return p


def _robot(path: Path | None) -> RobotFile:
    return builtin_robot() if path is None else read_robot_file(path)


def run(args) -> int:
    argv = list(args.argv)
    if argv and argv[0] == "simulate":
        return run_simulate(_simulate_parser().parse_args(argv[1:]))
    if argv and argv[0] == "truth":
        return run_truth(_truth_parser().parse_args(argv[1:]))
    if argv and argv[0] == "plot":
        return run_plot(_plot_parser().parse_args(argv[1:]))
    return run_fit(_fit_parser().parse_args(argv))


def run_fit(args) -> int:
    base = _robot(args.base)
    records = [read_record(p) for p in args.records]
    start = time.perf_counter()
    fits = tuple(fit_record(r) for r in records)
    cal = calibrate(records, base.robot, fit_tool_mass=args.tool_mass, fits=fits,
                    zeta0=base.damping_ratio)
    elapsed = time.perf_counter() - start
    rf = robot_file_from_calibration(cal, records)
    write_robot_file(args.out, rf)
    print(f"identified from {len(records)} records in {elapsed:.2f} s; wrote {args.out} "
          f"(fingerprint {rf.fingerprint})")
    for j in range(3):
        lo, hi = cal.stiffness_ci95[j]
        print(f"  K{j + 1} = {cal.stiffness[j]:10.1f} N m/rad  95 % [{lo:.1f}, {hi:.1f}] "
              f"(+-{100 * cal.band.stiffness_rel[j]:.2f} %)")
    print(f"  zeta = {cal.damping_ratio:.5f}  95 % [{cal.damping_ci95[0]:.5f}, "
          f"{cal.damping_ci95[1]:.5f}]")
    if cal.tool_mass_kg is not None:
        print(f"  tool mass = {cal.tool_mass_kg:.3f} kg  95 % [{cal.tool_mass_ci95[0]:.3f}, "
              f"{cal.tool_mass_ci95[1]:.3f}]")
    print(f"  condition number {cal.condition_number:.3g}, reduced chi-square "
          f"{cal.chi2_reduced:.3g}")
    for f, r in zip(cal.fits, cal.residuals, strict=True):
        modes = ", ".join(f"{fr:.2f} Hz (zeta {z:.4f})"
                          for fr, z in zip(f.frequencies_hz, f.damping_ratios, strict=True))
        print(f"  {f.record}: {modes}; residual {r.rms_normalised:.2f} sigma")
    for w in cal.warnings:
        print(f"  warning: {w}")
    if args.plots is not None:
        from app.identify_plots import record_png

        args.plots.mkdir(parents=True, exist_ok=True)
        for rec, fit in zip(records, cal.fits, strict=True):
            out = args.plots / f"{rec.name}.png"
            out.write_bytes(record_png(rec, fit, rf))
        print(f"  wrote {len(records)} PNGs to {args.plots}")
    return 0


def run_simulate(args) -> int:
    truth = _robot(args.truth)
    rng = np.random.default_rng(args.seed)
    poses = (ACCEPTANCE_POSES if not args.pose else np.deg2rad(np.array(args.pose)))
    direction = DIRECTION if args.direction is None else np.array(args.direction)
    ex = Excitation(kind=args.excitation, time_s=0.0, gun=Gun(), direction=direction)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for i, q in enumerate(poses):
        rec = simulate_record(truth.robot, q, truth.damping_ratio, name=f"pose{i + 1}",
                              excitation=ex, sample_rate_hz=args.rate_hz,
                              duration_s=args.duration_s, snr_db=args.snr_db, rng=rng)
        path = args.out_dir / f"{rec.name}.{args.format}"
        path.write_text(rec.to_csv() if args.format == "csv" else json.dumps(rec.to_dict()))
    cond = pose_conditioning(truth.robot, poses)
    print(f"wrote {len(poses)} records ({args.excitation}, {args.duration_s:g} s at "
          f"{args.rate_hz:g} Hz, SNR {args.snr_db:g} dB) of {truth.source} to {args.out_dir}; "
          f"pose conditioning {cond['stiffness']:.3g} ({cond['with_tool_mass']:.3g} with a "
          "tool mass)")
    return 0


def run_truth(args) -> int:
    base = builtin_robot().robot
    robot = replace(base, name="truth", stiffness=np.array(args.stiffness))
    robot = with_tool_mass(robot, args.tool_mass)
    rf = RobotFile(robot=robot, damping_ratio=args.damping_ratio,
                   tool_mass_kg=args.tool_mass or None, source=str(args.out))
    write_robot_file(args.out, rf)
    print(f"wrote {args.out} (fingerprint {rf.fingerprint})")
    return 0


def run_plot(args) -> int:
    from app.identify_plots import record_png

    rec = read_record(args.record)
    png = record_png(rec, fit_record(rec), _robot(args.robot))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(png)
    print(f"wrote {args.out}")
    return 0
