"""The peers: ZVD input shaping cancels the first mode at the target; the jerk-tuned ruckig
arrives within the tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.response import motion_response, target_modes
from planner.motion import JerkTunedRuckigBackend, MoveRequest, ZvdBackend, plan_move
from planner.motion.ruckig_backend import ruckig_profile
from planner.motion.shaping import shaped, zvd_impulses
from planner.validate import validate_move
from tests.planner.test_motion_support import ROBOT, assert_valid, random_requests


@pytest.mark.parametrize("zeta", [0.0, 0.02, 0.1])
def test_zvd_impulses(zeta):
    times, amp = zvd_impulses(100.0, zeta)
    assert amp.sum() == pytest.approx(1.0) and np.all(amp > 0)
    td = 2 * math.pi / (100.0 * math.sqrt(1 - zeta**2))
    assert times.tolist() == pytest.approx([0.0, td / 2, td])


def test_shaped_profile_is_the_convolution():
    lim = ROBOT.limits
    a, b = np.array([0.1, -0.7, 1.4]), np.array([0.14, -0.66, 1.35])
    base = ruckig_profile(a, b, lim.velocity, lim.acceleration, lim.jerk)
    times, amp = np.array([0.0, 0.013, 0.05]), np.array([0.2, 0.5, 0.3])
    out = shaped(base, times, amp)
    t = np.linspace(-0.01, out.duration + 0.01, 333)
    want = [sum(ai * base.evaluate(t - ti)[k] for ti, ai in zip(times, amp, strict=True))
            for k in range(3)]
    for k in range(3):
        assert np.allclose(out.evaluate(t)[k], want[k], atol=1e-12)
    assert out.duration == pytest.approx(base.duration + 0.05)


def test_zvd_cancels_the_first_mode():
    for req in random_requests(30, seed=21)[:13]:
        if not np.any(req.distance):
            continue
        lim = req.limits
        raw = ruckig_profile(req.current_q, req.target_q, lim.velocity, lim.acceleration,
                             lim.jerk)
        move = ZvdBackend().plan(req)
        assert_valid([move])
        tm = target_modes(ROBOT, req.target_q)
        times, _ = zvd_impulses(float(tm.omega[0]), req.options.zeta)
        k = move.info["time_scale"]
        assert move.duration == pytest.approx(k * raw.duration + times[-1], rel=1e-12)
        # ZVD is designed in the modes frozen at the target: there it cancels mode 1 exactly
        # (under the model of record, modes following q(t), only approximately)
        base = motion_response(tm, req.options.zeta, *_kq(raw.time_scaled(k)))
        frozen = motion_response(tm, req.options.zeta, *_kq(move.profile))
        assert frozen.amplitudes[0] <= 1e-6 * base.amplitudes[0]
        assert frozen.amplitudes[0] < 1e-3 * frozen.amplitudes[1:].max()


def _kq(profile):
    return profile.knots, profile.qdd


def test_jerk_tuned_ruckig_arrives_settled():
    tuned = JerkTunedRuckigBackend()
    for req in random_requests(20, seed=22)[:13]:
        move = tuned.plan(req)
        assert_valid([move])
        tol = req.options.settle_tolerance_m
        if move.residual.tip_amplitude > tol:
            # no scale down to min_scale settles: the earliest-ready one, never later than
            # ruckig at the full jerk and a wait
            rk = plan_move(req, "ruckig")
            assert move.ready_time(tol) <= rk.ready_time(tol) * (1 + 1e-9)
        scale = move.info["jerk_scale"]
        assert 0 < scale <= 1
        peak = validate_move(move).peak_ratio["jerk"]
        if move.duration > 0 and "torque" not in move.status:
            assert peak == pytest.approx(scale, rel=1e-9)


def test_peers_on_a_torque_heavy_move_hold_the_limits():
    req = MoveRequest(ROBOT, np.array([0.0, 0.6, -0.2]), np.array([0.6, -0.9, 0.3]))
    for backend in (ZvdBackend(), JerkTunedRuckigBackend()):
        assert_valid([backend.plan(req)])


@pytest.mark.parametrize(("kind", "modes", "limit"), [("zvd_two", (0, 1), 1e-6),
                                                      ("ei", (0,), 0.08)])
def test_two_mode_zvd_and_ei_shapers(kind, modes, limit):
    """In the modes frozen at the target: ZVD on modes 1 and 2 in series cancels both; EI
    leaves at most about its 5 % design limit of mode 1 (damped, so a little more)."""
    from planner.motion.shaping import shaper  # noqa: PLC0415

    for req in random_requests(30, seed=22)[:6]:
        if not np.any(req.distance):
            continue
        tm = target_modes(ROBOT, req.target_q)
        times, amp = shaper(kind, tm.omega, req.options.zeta)
        assert amp.sum() == pytest.approx(1.0, rel=1e-12)
        move = ZvdBackend(kind=kind).plan(req)
        assert_valid([move])
        k = move.info["time_scale"]
        lim = req.limits
        raw = ruckig_profile(req.current_q, req.target_q, lim.velocity, lim.acceleration,
                             lim.jerk).time_scaled(k)
        base = motion_response(tm, req.options.zeta, *_kq(raw))
        frozen = motion_response(tm, req.options.zeta, *_kq(move.profile))
        for i in modes:
            assert frozen.amplitudes[i] <= limit * base.amplitudes[i]
