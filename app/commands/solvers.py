"""`rivetplan solvers`: compile the OCP's NLPs and the rigid-body functions every move uses to
machine code (`planner.motion.compiled`, `dynamics.compiled_code`), or list which are
compiled. Plans load the compiled ones from the solver directory."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from dynamics.compiled_code import compile_function, function_library
from dynamics.rigid_body import compiled_functions, reload_compiled
from dynamics.robot import paper_robot
from dynamics.robot_file import read_robot_file
from planner.motion import OcpBackend
from planner.motion import compiled as compiled_nlp
from planner.motion.ocp_problem import get_model


def register(sub) -> None:
    p = sub.add_parser("solvers", help="compile the OCP's NLPs and the rigid-body functions "
                                       "(gcc), or list the compiled ones")
    p.add_argument("action", choices=("compile", "status"))
    p.add_argument("--dir", type=Path, default=None,
                   help=f"solver directory (default ${compiled_nlp.ENV}, else the user's cache)")
    p.add_argument("--robot", type=Path, default=None,
                   help="robot file whose rigid-body functions to compile (default: the paper's "
                        "robot; the NLPs do not depend on the robot)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="gcc runs at once")
    p.set_defaults(run=run)


def run(args) -> int:
    backend = OcpBackend()
    robot = paper_robot() if args.robot is None else read_robot_file(args.robot).robot
    directory = args.dir or compiled_nlp.solver_dir()
    rows, functions = [], []
    if args.action == "compile":
        started = time.perf_counter()
        for velocity, torque, path in backend.compile(robot, directory, args.jobs):
            rows.append({"velocity_rows": velocity, "torque": torque, "library": str(path)})
        for fn in compiled_functions(robot):  # a fraction of a second each
            functions.append({"function": fn.name(),
                              "library": str(compile_function(fn, directory))})
        reload_compiled()
        print(json.dumps({"directory": str(directory), "compiled": rows,
                          "functions": functions,
                          "seconds": round(time.perf_counter() - started, 1)}, indent=2))
        return 0
    for velocity, torque in backend.compiled_variants():
        solver = get_model(robot, backend.n_intervals, velocity, torque, interpreted=True).solver
        path = compiled_nlp.library(solver, directory)
        rows.append({"velocity_rows": velocity, "torque": torque, "library": str(path),
                     "compiled": path.is_file()})
    for fn in compiled_functions(robot):
        path = function_library(fn, directory)
        functions.append({"function": fn.name(), "library": str(path),
                          "compiled": path.is_file()})
    print(json.dumps({"directory": str(directory), "nlps": rows, "functions": functions},
                     indent=2))
    return 0 if all(r["compiled"] for r in rows + functions) else 1
