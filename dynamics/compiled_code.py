"""CasADi functions as machine code, kept on disk between processes (the compiled libraries).

A CasADi function generated as C and compiled with gcc gives the same numbers as CasADi's
virtual machine, in less time. Compiling is never done while planning: `rivetplan solvers
compile` writes the libraries (the container does it when its image is built), and a process
loads a function's library when it is there and interprets the function otherwise.

The directory is `RIVETPLAN_SOLVER_DIR`, default `$XDG_CACHE_HOME/rivetplan/solvers`
(`~/.cache/...`). A library is named by a hash of its functions (their CasADi serialisation)
and of the CasADi version, so a changed model, robot or CasADi never loads a stale one.

This module holds what every compiled library shares (the directory, the names, gcc) and the
rigid-body functions' libraries (`load_function`, `compile_function`); the OCP's NLPs have
theirs in `planner.motion.compiled`.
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
    """gcc could not compile a library's functions (details: the command and its output)."""

    code = "compile_failed"


def solver_dir() -> Path:
    """Where the compiled libraries live (RIVETPLAN_SOLVER_DIR, else the user's cache)."""
    env = os.environ.get(ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rivetplan" / "solvers"


def library_name(prefix: str, functions: list[ca.Function]) -> str:
    """`prefix` + a hash of the functions (names and serialisations) and of CasADi's version."""
    digest = hashlib.sha256(ca.__version__.encode())
    for f in functions:
        digest.update(f.name().encode())
        digest.update(f.serialize().encode())
    return prefix + digest.hexdigest()[:24]


def compile_library(functions: list[ca.Function], path: Path,
                    flags: tuple[str, ...] = FLAGS) -> Path:
    """Generate the functions as C and compile them into the shared library `path` (a no-op
    when it is there); -> path. Raises CompileError when gcc fails."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_file():
        return path
    name = path.stem
    gen = ca.CodeGenerator(name, {"with_header": False})
    for f in functions:
        gen.add(f)
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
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


def function_library(fn: ca.Function, directory: Path | None = None) -> Path:
    """Where the compiled library of the one function `fn` is (or would be)."""
    return (directory or solver_dir()) / f"{library_name('fn_', [fn])}.so"


def load_function(fn: ca.Function, directory: Path | None = None) -> ca.Function:
    """`fn` from its compiled library when the solver directory holds one, else `fn` itself
    (the same inputs and outputs; a damaged file is interpreted, not loaded)."""
    path = function_library(fn, directory)
    if not path.is_file():
        return fn
    try:
        loaded = ca.external(fn.name(), str(path))
    except RuntimeError as exc:
        logger.warning("could not load %s (%s): interpreting %s", path, exc, fn.name())
        return fn
    logger.debug("loaded %s for %s", path.name, fn.name())
    return loaded


def compile_function(fn: ca.Function, directory: Path | None = None,
                     flags: tuple[str, ...] = FLAGS) -> Path:
    """Compile the one function `fn` into the solver directory (kept if there); -> its path."""
    return compile_library([fn], function_library(fn, directory), flags)


def is_compiled(fn: ca.Function) -> bool:
    """Whether `fn` (or the function it maps) runs from a compiled library."""
    while fn.class_name().endswith("Map"):  # Map, OmpMap, ThreadMap
        fn = fn.get_function(fn.get_function()[0])
    return fn.class_name().endswith("External")
