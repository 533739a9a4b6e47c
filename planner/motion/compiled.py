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
before (same iterates, slower). The directory, the names and the gcc step are shared with the
rigid-body functions' libraries (`dynamics.compiled_code`).
"""

from __future__ import annotations

import logging
from pathlib import Path

import casadi as ca

from dynamics.compiled_code import (  # noqa: F401 -- shared with the rigid-body libraries
    COMPILE_TIMEOUT_S,
    ENV,
    FLAGS,
    CompileError,
    compile_library,
    library_name,
    solver_dir,
)

logger = logging.getLogger(__name__)


def _functions(solver: ca.Function) -> list[ca.Function]:
    """The NLP (`nlp`: x, p -> f, g) and the functions IPOPT evaluates (nlp_f, nlp_g,
    nlp_jac_g, nlp_hess_l, ...): what a solver built from a library looks up by name."""
    return [solver.oracle()] + [solver.get_function(name) for name in solver.get_function()]


def key(solver: ca.Function) -> str:
    """The name of `solver`'s library: a hash of its functions and of CasADi's version."""
    return library_name("ocp_", _functions(solver))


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
    return compile_library(_functions(solver), library(solver, directory), flags)
