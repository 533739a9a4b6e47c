"""The Move interface: exact evaluation, the request's replayable JSON, the residual vibration
against an independent integration (RK45 of the modal equations on the evaluated motion)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from dynamics.reference import rk_motion_vibration
from dynamics.response import target_modes
from dynamics.robot import Limits, paper_robot
from planner.errors import InvalidParameterError
from planner.motion import (
    BACKENDS,
    MoveOptions,
    MoveRequest,
    OcpBackend,
    RuckigBackend,
    ToppraBackend,
    get_backend,
    plan_move,
)
from planner.motion.move import fast_target_modes, merge_knots, residual_of
from planner.motion.ruckig_backend import ruckig_profile

ROBOT = paper_robot()
Q0 = np.array([0.05, -0.72, 1.44])
Q1 = np.array([0.09, -0.69, 1.40])


def test_profile_evaluation_is_consistent_with_its_derivatives():
    lim = ROBOT.limits
    prof = ruckig_profile(Q0, Q1 + 0.4, lim.velocity, lim.acceleration, lim.jerk)
    t = np.linspace(0, prof.duration, 2001)
    q, qd, qdd, jerk = prof.evaluate(t)
    # integrate back with the trapezoid rule on a fine grid: q from qd, qd from qdd
    dt = np.diff(t)[:, None]
    inner = np.diff(np.searchsorted(prof.knots, t, side="right") - 1) == 0  # no knot inside
    assert inner.sum() > 1900
    assert np.allclose(np.diff(q, axis=0), (qd[1:] + qd[:-1]) / 2 * dt, atol=1e-9)
    assert np.allclose(np.diff(qd, axis=0)[inner], ((qdd[1:] + qdd[:-1]) / 2 * dt)[inner],
                       atol=1e-12)
    assert np.allclose(np.diff(qdd, axis=0)[inner], (jerk[:-1] * dt)[inner], atol=1e-9)
    assert np.allclose(q[0], Q0) and np.allclose(q[-1], Q1 + 0.4, atol=1e-12)
    # rests outside [0, T], jerk zero there
    before, after = prof.evaluate(np.array([-1.0])), prof.evaluate(np.array([prof.duration + 1]))
    assert np.allclose(before[0], Q0) and not np.any(before[3]) and not np.any(after[3])
    assert np.allclose(after[0], Q1 + 0.4, atol=1e-12)
    assert np.allclose(after[1], 0.0, atol=1e-12) and np.allclose(after[2], 0.0, atol=1e-12)


def test_time_scaling_divides_the_rates():
    lim = ROBOT.limits
    prof = ruckig_profile(Q0, Q1, lim.velocity, lim.acceleration, lim.jerk)
    slow = prof.time_scaled(2.0)
    t = np.linspace(0, prof.duration, 17)
    a, b = prof.evaluate(t), slow.evaluate(2.0 * t)
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        assert np.allclose(y, x / 2.0**k, atol=1e-15)
    assert slow.duration == pytest.approx(2 * prof.duration)


def test_merge_knots_joins_near_duplicates_and_keeps_the_end():
    out = merge_knots(np.array([0.0, 0.1, 0.3]), np.array([0.1 + 1e-14, 0.2, 0.3 + 1e-13]))
    assert out.tolist() == [0.0, 0.1, 0.2, 0.3 + 1e-13]


def test_request_json_round_trips_bit_for_bit():
    lim = Limits(np.array([1.0, 2.0, 3.0]) / 3, np.full(3, 7.0), np.full(3, 99.9),
                 np.array([1e3, 2e3, 3e3]))
    req = MoveRequest(ROBOT, Q0, Q1 + 1 / 3, lim,
                      MoveOptions(zeta=0.0, settle_tolerance_m=1e-4, residual_fraction=math.inf))
    back = MoveRequest.from_json(req.to_json())
    assert back.to_json() == req.to_json()
    assert np.array_equal(back.target_q, req.target_q)
    assert back.options == req.options and back.options.residual_fraction == math.inf
    assert back.robot.same_dynamics(ROBOT)


def test_robust_request_json_round_trips_with_its_band_and_states():
    from planner.band import Band  # noqa: PLC0415

    states = np.arange(12.0).reshape(2, 6) / 7
    req = MoveRequest(ROBOT, Q0, Q1, band=Band((0.05, 0.1, 1 / 3), 0.01, 0.04),
                      band_states=states)
    back = MoveRequest.from_json(req.to_json())
    assert back.to_json() == req.to_json()
    assert back.band == req.band and np.array_equal(back.band_states, states)
    # no band states given: every model departs in current_state
    plain = MoveRequest(ROBOT, Q0, Q1, current_state=np.ones(6), band=Band())
    assert np.array_equal(plain.band_states, np.ones((2, 6)))
    with pytest.raises(InvalidParameterError, match=r"band_states must be finite"):
        MoveRequest(ROBOT, Q0, Q1, band=Band(), band_states=np.zeros((3, 6)))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"current_q": [0.0, 0.0]}, r"current_q must have shape \(3,\)"),
        ({"target_q": [0.0, np.nan, 0.0]}, r"target_q\[1\] must be finite"),
        ({"target_q": [3.1, 0.0, 0.0]}, r"target_q\[0\] = 3.1 rad is outside the joint range"),
    ],
)
def test_request_refuses_bad_poses(kwargs, match):
    args = {"robot": ROBOT, "current_q": Q0, "target_q": Q1, **kwargs}
    with pytest.raises(InvalidParameterError, match=match):
        MoveRequest(**args)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"zeta": 1.0}, r"options.zeta must be in \[0, 1\)"),
        ({"settle_tolerance_m": 0.0}, r"settle_tolerance_m must be finite and > 0"),
        ({"residual_fraction": -1.0}, r"residual_fraction must be > 0"),
        ({"vibration_weight_s": True}, r"vibration_weight_s must be a number"),
    ],
)
def test_options_refuse_bad_values(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        MoveOptions(**kwargs)


def test_fast_target_modes_equal_the_numpy_ones():
    rng = np.random.default_rng(5)
    for q in rng.uniform(-2.5, 2.5, size=(20, 3)):
        a, b = target_modes(ROBOT, q), fast_target_modes(ROBOT, q)
        for name in ("omega", "shapes", "mass", "jacobian"):
            x, y = getattr(a, name), getattr(b, name)
            assert np.allclose(x, y, rtol=1e-10, atol=1e-12 * np.abs(x).max()), name


@pytest.mark.parametrize("zeta", [0.0, 0.02])
def test_residual_matches_scipy_on_the_model_of_record(zeta):
    """M(q(t)) d'' + C(q(t)) d' + K d = -M(q(t)) qdd(t) from a ringing departure state,
    integrated by scipy with the matrices of the pose the arm is at, against Move.residual
    (its state, and its modal state and energy in the target's modes)."""
    x0 = np.r_[2e-5, -1e-5, 1e-5, 1e-3, 0.0, -2e-3]
    req = MoveRequest(ROBOT, Q0, Q1, options=MoveOptions(zeta=zeta), current_state=x0)
    move = plan_move(req, "ruckig")
    y = rk_motion_vibration(ROBOT, zeta, move.profile, x0, rtol=1e-10, atol=1e-15)
    scale = np.abs(y).max()
    assert np.allclose(move.residual.state, y, rtol=0, atol=5e-3 * scale)
    tm = target_modes(ROBOT, Q1)
    eta, eta_d = tm.participation @ y[:3], tm.participation @ y[3:]
    energy = 0.5 * np.sum(eta_d**2 + tm.omega**2 * eta**2)
    assert move.residual.energy == pytest.approx(energy, rel=1e-2)


def test_settle_time_is_where_the_envelope_meets_the_tolerance():
    move = plan_move(MoveRequest(ROBOT, Q0, Q1), "ruckig")
    tol = move.request.options.settle_tolerance_m
    assert move.residual.tip_amplitude > tol  # ruckig rings (MODEL.md)
    ts = move.settle_time()
    assert move.residual.envelope(ts) == pytest.approx(tol, rel=1e-9)
    assert move.ready_time() == pytest.approx(move.duration + ts)
    assert move.settle_time(1.0) == 0.0
    assert move.summary()["settle_time_s"] == ts


def test_residual_of_a_rest_is_zero():
    req = MoveRequest(ROBOT, Q0, Q0)
    for name in ("ruckig", "toppra", "ocp"):
        move = plan_move(req, name)
        assert move.duration == 0.0 and move.residual.energy == 0.0
        assert move.settle_time() == 0.0
        q, qd, _, _ = move.evaluate(np.array([0.0, 1.0]))
        assert np.array_equal(q, np.stack([Q0, Q0])) and not qd.any()


def test_backends_pickle_and_plan_alike():
    req = MoveRequest(ROBOT, Q0, Q1)
    for backend in (RuckigBackend(), ToppraBackend(), OcpBackend()):
        clone = pickle.loads(pickle.dumps(backend))
        a, b = backend.plan(req), clone.plan(req)
        assert a.duration == pytest.approx(b.duration, rel=1e-12)
        assert a.backend == b.backend


def test_plan_move_by_name_and_unknown_names():
    assert set(BACKENDS) >= {"ocp", "ruckig", "toppra"}
    assert get_backend("ocp") is get_backend("ocp")
    with pytest.raises(InvalidParameterError, match="unknown motion backend 'bogus'"):
        plan_move(MoveRequest(ROBOT, Q0, Q1), "bogus")
    move = plan_move(MoveRequest(ROBOT, Q0, Q1))
    assert move.backend == "ocp"
    assert residual_of(move.request, move.profile).energy == pytest.approx(move.residual.energy)
