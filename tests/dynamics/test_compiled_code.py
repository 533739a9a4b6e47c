"""The rigid-body functions compiled to machine code: the same numbers bit for bit as the
interpreted ones, a library per robot, damaged libraries never loaded, gcc's failures typed."""

import shutil
from dataclasses import replace

import numpy as np
import pytest

from dynamics import compiled_code
from dynamics.rigid_body import (
    compiled_functions,
    mapped_torque_gravity,
    mass_and_jacobian,
    reload_compiled,
)
from dynamics.robot import paper_robot

ROBOT = paper_robot()

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")


@pytest.fixture
def solver_dir(tmp_path, monkeypatch):
    """An empty solver directory for this test; the loaded functions forgotten around it."""
    monkeypatch.setenv(compiled_code.ENV, str(tmp_path))
    reload_compiled()
    yield tmp_path
    monkeypatch.undo()
    reload_compiled()


def _evaluate(n: int, seed: int):
    rng = np.random.default_rng(seed)
    q, qd, qdd = (rng.uniform(-3, 3, (n, 3)) for _ in range(3))
    mass, jac = mass_and_jacobian(ROBOT, q)
    tau, g = (x.full() for x in mapped_torque_gravity(ROBOT, n)(q.T, qd.T, qdd.T))
    return mass, jac, tau, g


def _compiled_now(n: int) -> list[bool]:
    return [compiled_code.is_compiled(compiled_code.load_function(fn))
            for fn in compiled_functions(ROBOT)] + [
        compiled_code.is_compiled(mapped_torque_gravity(ROBOT, n))]


def test_compiled_functions_give_the_interpreted_numbers_bit_for_bit(solver_dir):
    before = [_evaluate(n, seed=n) for n in (1, 7, 60)]
    assert _compiled_now(7) == [False, False, False]
    for fn in compiled_functions(ROBOT):
        path = compiled_code.compile_function(fn, solver_dir)
        assert path.is_file() and path.parent == solver_dir and path.name.startswith("fn_")
    reload_compiled()
    assert _compiled_now(7) == [True, True, True]
    after = [_evaluate(n, seed=n) for n in (1, 7, 60)]
    for a, b in zip(before, after, strict=True):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)


def test_each_robot_has_its_own_library(solver_dir):
    heavier = replace(ROBOT, masses=ROBOT.masses * 1.1)
    names = {compiled_code.function_library(fn).name for fn in compiled_functions(ROBOT)}
    other = {compiled_code.function_library(fn).name for fn in compiled_functions(heavier)}
    assert len(names) == 2 and not names & other
    for fn in compiled_functions(ROBOT):
        compiled_code.compile_function(fn, solver_dir)
    reload_compiled()
    assert not any(compiled_code.is_compiled(compiled_code.load_function(fn))
                   for fn in compiled_functions(heavier))


def test_a_damaged_library_is_interpreted_not_loaded(solver_dir, caplog):
    fn = compiled_functions(ROBOT)[0]
    compiled_code.function_library(fn, solver_dir).write_bytes(b"not a shared library")
    with caplog.at_level("WARNING"):
        assert compiled_code.load_function(fn) is fn
    assert "could not load" in caplog.text
    mass, _ = mass_and_jacobian(ROBOT, np.zeros((2, 3)))
    assert np.all(np.isfinite(mass))


def test_gcc_failing_is_a_typed_error(solver_dir):
    fn = compiled_functions(ROBOT)[1]
    with pytest.raises(compiled_code.CompileError) as err:
        compiled_code.compile_function(fn, solver_dir, flags=("-fno-such-flag-rivetplan",))
    assert err.value.details[0]["command"][0] == "gcc"
    assert not compiled_code.function_library(fn, solver_dir).exists()
