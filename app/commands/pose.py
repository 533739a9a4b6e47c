"""`rivetplan pose`: the analysis of one pose as one JSON object (POST /v1/analysis/pose)."""

from __future__ import annotations

import json

import numpy as np

from dynamics.impact import Gun
from dynamics.pose_analysis import analyse_pose
from dynamics.robot import paper_robot


def register(sub) -> None:
    p = sub.add_parser("pose", help="analyse one pose of the default robot and gun (JSON)")
    p.add_argument("--q", nargs=3, type=float, required=True, metavar=("Q1", "Q2", "Q3"))
    p.add_argument("--qd", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("V1", "V2", "V3"))
    p.add_argument(
        "--qdd", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("A1", "A2", "A3")
    )
    p.add_argument("--deg", action="store_true", help="angles in degrees (and deg/s, deg/s^2)")
    p.set_defaults(run=run)


def run(args) -> int:
    scale = np.pi / 180 if args.deg else 1.0
    q, qd, qdd = (scale * np.array(v, dtype=float) for v in (args.q, args.qd, args.qdd))
    result = analyse_pose(paper_robot(), q, qd, qdd, Gun())
    print(json.dumps(result.to_dict(), indent=2))
    return 0
