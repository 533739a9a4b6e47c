"""The OCP's NLP functions compiled to machine code, kept on disk between processes.

IPOPT evaluates the constraint Jacobian and the Hessian of the Lagrangian at every iteration,
by default in CasADi's SX virtual machine. The same functions generated as C and compiled with
gcc -O1 give the same iterates in less time: `python bench/compiled.py` (a plan's own legs,
compiled and interpreted alternating leg by leg) measures how much. Compiling one NLP takes
23-52 s on this 2-core machine, so it is never done while planning: `rivetplan solvers
compile` (the container does it when its image is built) writes one shared library per NLP
into the solver directory, and a process that builds an NLP whose library is there loads it
instead of interpreting the functions. -O0 compiles in seconds but ran no faster than the
virtual machine here.

The directory is `RIVETPLAN_SOLVER_DIR`, default `$XDG_CACHE_HOME/rivetplan/solvers`
(`~/.cache/...`). A library is named by a hash of the NLP's functions (their CasADi
serialisation) and of the CasADi version, so a changed model, robot or CasADi never loads a
stale one. Without the directory, or without a library for an NLP, the NLP is interpreted as
before (same iterates, slower).
"""

from __future__ import annotations

import hashlib
import logging
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from dynamics.errors import RivetplanError

logger = logging.getLogger(__name__)

ENV = "RIVETPLAN_SOLVER_DIR"
FLAGS = ("-O1",)
COMPILE_TIMEOUT_S = 1800.0


class CompileError(RivetplanError):
    """gcc could not compile an NLP's functions (details: the command and its output)."""

    code = "compile_failed"


def solver_dir() -> Path:
    """Where the compiled NLPs live (RIVETPLAN_SOLVER_DIR, else the user's cache)."""
    env = os.environ.get(ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rivetplan" / "solvers"


def _functions(solver: ca.Function) -> list[ca.Function]:
    """The NLP (`nlp`: x, p -> f, g) and the functions IPOPT evaluates (nlp_f, nlp_g,
    nlp_jac_g, nlp_hess_l, ...): what a solver built from a library looks up by name."""
    return [solver.oracle()] + [solver.get_function(name) for name in solver.get_function()]


def key(solver: ca.Function) -> str:
    """The name of `solver`'s library: a hash of its functions and of CasADi's version."""
    digest = hashlib.sha256(ca.__version__.encode())
    for f in _functions(solver):
        digest.update(f.name().encode())
        digest.update(f.serialize().encode())
    return "ocp_" + digest.hexdigest()[:24]


def library(solver: ca.Function, directory: Path | None = None) -> Path:
    """Where `solver`'s compiled library is (or would be)."""
    return (directory or solver_dir()) / f"{key(solver)}.so"


def load(solver: ca.Function, opts: dict, directory: Path | None = None) -> ca.Function:
    """`solver` with its functions from the compiled library if the solver directory holds
    one, else `solver` itself. opts: the options `solver` was built with (a custom Hessian
    among them is in the library)."""
    directory = directory or solver_dir()
    if not directory.is_dir():
        return solver
    path = library(solver, directory)
    if not path.is_file():
        logger.info("no compiled library %s for %s: interpreting it", path.name, solver.name())
        return solver
    kept = {k: v for k, v in opts.items() if k != "hess_lag"}
    try:
        loaded = ca.nlpsol(solver.name(), "ipopt", str(path), kept)
    except RuntimeError as exc:  # a damaged file: interpret rather than fail the plan
        logger.warning("could not load %s (%s): interpreting %s", path, exc, solver.name())
        return solver
    logger.debug("loaded %s for %s", path.name, solver.name())
    return loaded


def is_compiled(solver: ca.Function) -> bool:
    """Whether `solver` evaluates its functions from a compiled library."""
    return solver.get_function("nlp_jac_g").class_name() != "SXFunction"


def compile_solver(solver: ca.Function, directory: Path | None = None,
                   flags: tuple[str, ...] = FLAGS) -> Path:
    """Generate `solver`'s functions as C and compile them into the solver directory (a no-op
    when the library is there); -> its path. Raises CompileError when gcc fails."""
    directory = directory or solver_dir()
    directory.mkdir(parents=True, exist_ok=True)
    path = library(solver, directory)
    if path.is_file():
        return path
    name = path.stem
    gen = ca.CodeGenerator(name, {"with_header": False})
    for f in _functions(solver):
        gen.add(f)
    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        source = Path(tmp) / f"{name}.c"
        source.write_text(gen.dump())
        built = Path(tmp) / f"{name}.so"
        cmd = ["gcc", *flags, "-shared", "-fPIC", "-o", str(built), str(source), "-lm"]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S,
                                  check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CompileError(f"could not run {' '.join(cmd)}: {exc}",
                               [{"command": cmd}]) from exc
        if done.returncode != 0:
            raise CompileError(f"gcc failed on {name} ({done.returncode})",
                               [{"command": cmd, "stderr": done.stderr[-2000:]}])
        os.replace(built, path)  # atomic: a process that loads it sees all of it or nothing
    return path
