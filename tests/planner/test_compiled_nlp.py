"""The OCP's NLPs compiled to machine code: same moves as interpreted, stale or damaged
libraries never loaded, gcc's failures typed."""

import shutil

import numpy as np
import pytest

from dynamics.compiled_code import compile_function
from dynamics.rigid_body import compiled_functions
from dynamics.robot import paper_robot
from planner.motion import compiled
from planner.motion.ocp import OcpBackend
from planner.motion.ocp_problem import _MODELS, get_model
from planner.motion.samples import ringing_hops

ROBOT = paper_robot()
N = OcpBackend().n_intervals

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")


@pytest.fixture
def solver_dir(tmp_path, monkeypatch):
    """An empty solver directory for this test, and a per-process NLP cache of its own."""
    monkeypatch.setenv(compiled.ENV, str(tmp_path))
    saved = dict(_MODELS)
    _MODELS.clear()
    yield tmp_path
    _MODELS.clear()
    _MODELS.update(saved)


def _plan_all(reqs):
    backend = OcpBackend(fire_lp=False)
    return [backend.plan(r) for r in reqs]


def test_a_compiled_nlp_plans_the_same_moves_as_the_interpreted_one(solver_dir):
    """Moves from blow-train ringing with the NLPs they use compiled (-O0 here: the same code
    path as -O1, compiled in seconds): same statuses, iterations and profiles."""
    reqs = ringing_hops(ROBOT, 6, seed=11)
    interpreted = _plan_all(reqs)
    used = {m.info.get("torque_mode") for m in interpreted}
    assert used == {"none", "linear"}, used  # both compiled NLPs, and only those, are used
    assert not any(m.info.get("velocity_constraints") for m in interpreted)
    originals = {}
    for torque in ("none", "linear"):
        originals[torque] = get_model(ROBOT, N, False, torque, interpreted=True).solver
        path = compiled.compile_solver(originals[torque], solver_dir, flags=("-O0",))
        assert path.is_file() and path.parent == solver_dir
    _MODELS.clear()
    for torque in ("none", "linear"):
        assert not compiled.is_compiled(originals[torque])
        assert compiled.is_compiled(get_model(ROBOT, N, False, torque).solver)
    again = _plan_all(reqs)
    for a, b in zip(interpreted, again, strict=True):
        assert a.status == b.status
        assert a.info.get("iterations") == b.info.get("iterations")
        np.testing.assert_allclose(a.profile.q, b.profile.q, rtol=0, atol=1e-9)
        assert a.residual.tip_amplitude == pytest.approx(b.residual.tip_amplitude, rel=1e-6)


def test_each_nlp_has_its_own_library_and_a_missing_one_is_interpreted(solver_dir):
    small = get_model(ROBOT, N, False, "none", interpreted=True).solver
    wider = get_model(ROBOT, N, True, "none", interpreted=True).solver
    assert compiled.key(small) != compiled.key(wider)
    assert compiled.key(small) == compiled.key(get_model(ROBOT, N, False, "none",
                                                         interpreted=True).solver)
    assert compiled.load(small, {}) is small  # nothing compiled yet


def test_a_damaged_library_is_interpreted_not_loaded(solver_dir, caplog):
    small = get_model(ROBOT, N, False, "none", interpreted=True).solver
    compiled.library(small, solver_dir).write_bytes(b"not a shared library")
    with caplog.at_level("WARNING"):
        assert compiled.load(small, {}) is small
        assert not compiled.is_compiled(get_model(ROBOT, N, False, "none").solver)
    assert "could not load" in caplog.text


def test_gcc_failing_is_a_typed_error(solver_dir):
    small = get_model(ROBOT, N, False, "none", interpreted=True).solver
    with pytest.raises(compiled.CompileError) as err:
        compiled.compile_solver(small, solver_dir, flags=("-fno-such-flag-rivetplan",))
    assert err.value.details[0]["command"][0] == "gcc"
    assert not compiled.library(small, solver_dir).exists()


def test_only_the_robot_independent_nominal_nlps_are_compiled():
    variants = OcpBackend().compiled_variants()
    assert variants == [(False, "none"), (False, "linear"), (True, "none"), (True, "linear")]
    assert OcpBackend(ipopt=(("ipopt.tol", 1e-6),)).compiled_variants() == []


def test_the_solvers_command_lists_what_is_compiled(solver_dir, monkeypatch, capsys):
    """`rivetplan solvers status`: the four NLPs and the two rigid-body functions, none
    compiled in an empty directory (exit 1), then the ones compiled here found (-O0: the same
    code path, compiled in seconds)."""
    import json

    import app.cli as cli

    monkeypatch.setattr(cli, "COMMANDS", ("solvers",))
    assert cli.main(["solvers", "status", "--dir", str(solver_dir)]) == 1
    rows = json.loads(capsys.readouterr().out)["nlps"]
    assert [(r["velocity_rows"], r["torque"], r["compiled"]) for r in rows] == [
        (False, "none", False), (False, "linear", False), (True, "none", False),
        (True, "linear", False)]
    compiled.compile_solver(get_model(ROBOT, N, False, "none", interpreted=True).solver,
                            solver_dir, flags=("-O0",))
    assert cli.main(["solvers", "status", "--dir", str(solver_dir)]) == 1
    out = json.loads(capsys.readouterr().out)
    assert [r["compiled"] for r in out["nlps"]] == [True, False, False, False]
    assert [(r["function"], r["compiled"]) for r in out["functions"]] == [
        ("mass_jacobian", False), ("torque_gravity", False)]
    compile_function(compiled_functions(ROBOT)[0], solver_dir)
    assert cli.main(["solvers", "status", "--dir", str(solver_dir)]) == 1
    out = json.loads(capsys.readouterr().out)
    assert [r["compiled"] for r in out["functions"]] == [True, False]
