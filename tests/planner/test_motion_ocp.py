"""The vibration-aware OCP: every move through the validator, less residual energy than
ruckig on the same moves, the NLP's closed-form modal states and residual against
motion_response, one solver per robot reused, the fallback to ruckig."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.kinematics import ik_all
from dynamics.response import motion_response, target_modes
from planner.motion import MoveRequest, OcpBackend, RuckigBackend, ToppraBackend, ocp_model
from planner.motion import ocp as ocp_module
from planner.motion.move import residual_of
from planner.motion.ruckig_backend import ruckig_profile
from tests.planner.test_motion_support import (
    ROBOT,
    assert_valid,
    plan_all,
    random_requests,
    torque_heavy_request,
)

BACKEND = OcpBackend()
MODEL_ERROR = 0.25  # of the tolerance: target-frozen NLP vs the model of record, one round


@pytest.mark.parametrize("group", range(4))
def test_1000_random_moves_valid_and_quieter_than_ruckig(group):
    reqs = random_requests(1000, seed=13)[group * 250 : (group + 1) * 250]
    moves = plan_all(BACKEND, reqs)
    assert_valid(moves)
    fallbacks = over = missed = worse = 0
    for req, m in zip(reqs, moves, strict=True):
        tol = req.options.settle_tolerance_m
        lim = req.limits
        raw = ruckig_profile(req.current_q, req.target_q, lim.velocity, lim.acceleration,
                             lim.jerk)
        ruckig_res = residual_of(req, raw)
        if m.status.startswith("ocp_fallback"):
            fallbacks += 1
            assert m.backend == "ruckig"
            continue
        assert m.backend == "ocp"
        assert m.status in ("optimal", "warm_start_optimal")
        wait = m.info.get("wait_nlp_s", 0.0)
        if m.status == "optimal" and m.info.get("residual_slack", 0.0) == 0.0:
            # the bound holds at the NLP's first blow under the model of record, to within
            # what one correction round leaves of the target-frozen model's error
            bound = req.options.residual_fraction * tol
            over += m.residual.envelope(wait) > bound + MODEL_ERROR * tol
        if ruckig_res.tip_amplitude > tol:  # ruckig rings: the OCP must be quieter
            rk_ready = raw.duration + ruckig_res.settle_time(tol)
            # the OCP's NLP freezes the modes at the target: on the largest moves its
            # corrected model can still miss the model of record (counted, not excused)
            worse += (m.residual.energy >= ruckig_res.energy
                      or m.ready_time() >= 1.05 * rk_ready
                      or (ruckig_res.settle_time(tol) > 0.1 and m.ready_time() >= rk_ready))
        assert m.duration >= raw.duration * (1 - 1e-9)  # ruckig is time-optimal
        if "residual_tip_nlp_m" in m.info:
            # the NLP's closed-form residual at its first blow (modes frozen at the target,
            # corrected towards the model of record) against the emitted move's under the
            # model of record, at the same wait
            # (a correction round runs only when the exact one breaks the bound)
            nlp, exact = m.info["residual_tip_nlp_m"], m.residual.envelope(wait)
            bound = req.options.residual_fraction * tol
            missed += exact > max(nlp, bound) + MODEL_ERROR * tol
    assert fallbacks <= 2  # of 250
    # large random moves (elbow flips) are where the target-frozen NLP is far from the model
    # of record; the correction rounds bring most in, the rest wait (settle computed exactly)
    print(f"group {group}: over the bound {over}, NLP off {missed}, worse than ruckig {worse}"
          " of 250")
    assert over <= 25 and missed <= 25 and worse <= 8


def test_hole_step_of_25_mm_is_ready_long_before_ruckig():
    q = ik_all(ROBOT, np.array([[0.75, 0.0, 0.0], [0.75, 0.025, 0.0]])).q[:, 0]
    req = MoveRequest(ROBOT, q[0], q[1])
    ocp, rk = BACKEND.plan(req), RuckigBackend().plan(req)
    assert rk.residual.tip_amplitude > 0.5e-3 and rk.settle_time() > 1.0  # MODEL.md
    assert ocp.residual.tip_amplitude < 0.1 * req.options.settle_tolerance_m
    assert ocp.ready_time() < 0.3 * rk.ready_time()
    assert ocp.duration < 1.2 * rk.duration


@pytest.mark.parametrize("zeta", [0.0, 0.02, 0.3])
def test_arrival_coefficients_equal_motion_response(zeta):
    rng = np.random.default_rng(15)
    tm = target_modes(ROBOT, np.array([0.3, -0.8, 1.5]))
    for n, h in ((16, 0.01), (9, 2e-5), (30, 0.05)):
        qdd = np.vstack([np.zeros(3), rng.normal(0, 5, (n - 1, 3)), np.zeros(3)])
        c = ocp_model.arrival_coefficients(tm.omega, zeta, h, n)
        z = (c * -(qdd[1:-1] @ tm.participation.T)).sum(axis=0)
        wd = tm.omega * math.sqrt(1 - zeta**2)
        res = motion_response(tm, zeta, np.arange(n + 1) * h, qdd)
        scale = np.abs(z).max() / wd.min()
        assert np.allclose(z.imag / wd, res.eta, rtol=1e-9, atol=1e-12 * scale)
        eta_dot = (-zeta * tm.omega * z.imag + wd * z.real) / wd
        assert np.allclose(eta_dot, res.eta_dot, rtol=1e-9, atol=1e-12 * scale * wd.max())


def test_the_arrival_gain_equals_the_forward_recursion():
    """`ocp_modes.arrival_gain` (backward products of the intervals' real transitions) and
    `propagate_pieces` (every unit input propagated forward) are two computations of the
    same linear map: they agree to rounding on random modes, participations and remaps."""
    from planner.motion import ocp_modes  # noqa: PLC0415

    rng = np.random.default_rng(3)
    n = 20
    om = rng.uniform(60.0, 800.0, (n, 3))
    part = rng.normal(size=(n, 3, 3))
    remap = np.eye(3) + 0.3 * rng.normal(size=(n, 3, 3))
    params = np.concatenate([om, part.reshape(n, 9), remap.reshape(n, 9)], axis=1).ravel()
    b = 3 * (n - 1)
    acc = np.zeros((b + 1, n + 1, 3))
    acc[np.arange(b), 1 + np.arange(b) // 3, np.arange(b) % 3] = 1.0
    z0 = np.zeros((b + 1, 3), dtype=complex)
    z0[-1] = [1 + 2j, -0.5j, 0.3]
    h = np.array([0.003, 0.011])
    target = om[-1] * 1.1
    fwd = ocp_modes.propagate_pieces(params, target, 0.02, h, acc, z0)
    gain, carried = ocp_modes.arrival_gain(params, target, 0.02, h, z0[-1])
    np.testing.assert_allclose(gain, fwd[:, :-1], rtol=0, atol=1e-12 * np.abs(gain).max())
    np.testing.assert_allclose(carried, fwd[:, -1], rtol=0, atol=1e-12 * np.abs(carried).max())


def test_the_retry_form_of_the_jerk_limit_plans_the_same_moves():
    """IPOPT's retry keeps the jerk limit as two linear rows per interval and joint (6 N)
    where the first try has one two-sided quotient row (3 N): its bounds follow its layout,
    and on seeded moves from a blow train's ringing it plans valid moves that fire as soon
    (within 2 %) as the quotient form's."""
    from planner.motion import plan_move  # noqa: PLC0415
    from planner.motion.ocp_problem import get_model  # noqa: PLC0415
    from planner.motion.samples import ringing_hops  # noqa: PLC0415
    from planner.validate import validate_move  # noqa: PLC0415

    reqs = ringing_hops(ROBOT, 4, seed=21)
    two = get_model(ROBOT, 16, False, "none", (("two_row_jerk", True),)).lay
    one = get_model(ROBOT, 16, False, "none", ()).lay
    assert two.g_jerk.stop - two.g_jerk.start == 6 * 16
    assert one.g_jerk.stop - one.g_jerk.start == 3 * 16
    tol = 5e-5
    for req in reqs:
        quotient = plan_move(req, OcpBackend(fire_lp=False))
        rows = plan_move(req, OcpBackend(fire_lp=False, ipopt=(("two_row_jerk", True),)))
        assert rows.status == quotient.status == "optimal"
        assert validate_move(rows).ok
        assert rows.ready_time(tol) == pytest.approx(quotient.ready_time(tol), rel=0.02)


def test_the_solver_is_built_once_and_reused():
    reqs = random_requests(6, seed=16)
    BACKEND.plan(reqs[0])
    before = {k: id(v.solver) for k, v in ocp_module._MODELS.items()}
    plan_all(BACKEND, reqs)
    after = {k: id(v.solver) for k, v in ocp_module._MODELS.items() if k in before}
    assert after == before
    assert len(ocp_module._MODELS) <= len(before) + 4  # at most the other variants appear


def test_failure_falls_back_to_ruckig_and_says_so():
    never = (("ipopt.max_iter", 0),)
    backend = OcpBackend(ipopt=never, retry_ipopt=never)
    req = random_requests(1, seed=17)[0]
    req = MoveRequest(ROBOT, req.current_q, req.current_q + 0.04)
    move = backend.plan(req)
    assert move.backend == "ruckig"
    assert move.status.startswith("ocp_fallback (ocp: IPOPT: Maximum_Iterations_Exceeded)")
    assert "ocp_failure" in move.info
    assert_valid([move])


def test_holds_the_torque_limit_that_ruckig_breaks_and_beats_both():
    req = torque_heavy_request()
    ocp = BACKEND.plan(req)
    assert_valid([ocp])
    assert ocp.backend == "ocp" and ocp.info["torque_constraints"]
    rk, tp = RuckigBackend().plan(req), ToppraBackend().plan(req)
    assert rk.status.startswith("time_scaled_for_torque")
    assert ocp.ready_time() < min(rk.ready_time(), tp.ready_time())


def test_velocity_rows_join_when_the_validator_finds_the_move_too_fast(monkeypatch):
    from planner.motion import ocp_problem
    from planner.validate import validate_trajectory

    # a long joint-1 swing: ruckig cruises at the velocity limit
    req = MoveRequest(ROBOT, np.array([-2.0, -0.6, 1.4]), np.array([2.0, -0.6, 1.4]))
    predicted = BACKEND.plan(req)
    assert predicted.backend == "ocp" and predicted.info["velocity_constraints"]
    assert "velocity_rows_added" not in predicted.info
    monkeypatch.setattr(ocp_problem, "VELOCITY_NEAR", math.inf)  # never predicted
    lazy = BACKEND.plan(req)
    assert lazy.backend == "ocp" and lazy.info["velocity_rows_added"]
    assert lazy.info["velocity_constraints"]
    assert_valid([lazy])
    peak = validate_trajectory(lazy.profile, ROBOT, req.limits).peak_ratio["velocity"]
    assert 0.99 < peak <= 1.0 + 1e-9  # the limit binds, and holds
    assert lazy.duration == pytest.approx(predicted.duration, rel=1e-3)
