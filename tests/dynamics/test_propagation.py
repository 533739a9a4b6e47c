"""Piecewise-frozen propagation against scipy's integration of the model of record, and the
recoil sign of the gun's force on the arm."""

import numpy as np
import pytest

from dynamics.impact import Gun
from dynamics.kinematics import jacobian
from dynamics.propagation import (
    free_transition,
    motion_vibration,
    pose_modes,
    tip_envelope,
)
from dynamics.reference import rk_motion_vibration
from dynamics.response import free_vibration, impact_deflection, impact_end_state
from dynamics.robot import paper_robot
from planner.motion.move import Profile
from planner.motion.ruckig_backend import ruckig_profile

ROBOT = paper_robot()
LIM = ROBOT.limits
X0 = np.r_[1e-5, -2e-5, 3e-5, 0.0, 1e-3, -1e-3]  # a ringing state [rad, rad/s]


def _tip_error(q_end, x, ref):
    return float(tip_envelope(pose_modes(ROBOT, q_end), 0.02, x - ref)[0])


@pytest.mark.parametrize(
    ("qa", "qb", "rel"),
    [
        ([0.3, -0.6, 1.4], [0.35, -0.58, 1.38], 2e-3),  # a 25 mm hop
        ([0.3, -1.0, 1.6], [0.5, 1.0, -1.6], 5e-3),  # an elbow flip: q2 by 2 rad, q3 by 3.2
    ],
)
def test_propagation_converges_to_the_model_of_record(qa, qb, rel):
    """Against scipy (DOP853, modes and M recomputed at q(t) every step), from a ringing state:
    the arrival tip envelope error is below `rel` of the arrival's own envelope, and the
    frozen-at-the-target model is far worse on the flip (what the first round did)."""
    qa, qb = np.array(qa), np.array(qb)
    p = ruckig_profile(qa, qb, LIM.velocity, LIM.acceleration, LIM.jerk)
    ref = rk_motion_vibration(ROBOT, 0.02, p, X0, rtol=1e-9, atol=1e-14)
    size = float(tip_envelope(pose_modes(ROBOT, qb), 0.02, ref)[0])
    fine = motion_vibration(ROBOT, 0.02, p, X0)
    assert _tip_error(qb, fine.final, ref) < rel * size
    frozen = motion_vibration(ROBOT, 0.02, p, X0, dq_piece=100.0,
                              max_piece_s=np.inf)  # one piece per knot
    if np.abs(qb - qa).max() > 1.0:
        assert _tip_error(qb, frozen.final, ref) > 20 * rel * size


def test_a_move_that_cancels_a_ringing_converges_at_its_first_blow():
    """A 16-interval OCP move cancelling a blow train's ringing arrives with a small remainder
    of large terms: against scipy the envelope at its first blow is within 0.5 % of the
    0.05 mm tolerance. Pieces bounded by the joint turn alone (one per 12 ms knot interval
    here) left 5 % on one of these moves (bench/propagation.py): the duration bound matters."""
    from dynamics.propagation import modal_amplitudes  # noqa: PLC0415
    from planner.motion import OcpBackend, plan_move  # noqa: PLC0415
    from planner.motion.samples import ringing_hops  # noqa: PLC0415

    tol = 5e-5
    worst, worst_old = 0.0, 0.0
    for req in ringing_hops(ROBOT, 3, seed=11):
        move = plan_move(req, OcpBackend(fire_lp=False))
        tm = pose_modes(ROBOT, req.target_q)
        decay = np.exp(-0.02 * tm.omega[0] * move.settle_time(tol))
        ref = rk_motion_vibration(ROBOT, 0.02, move.profile, req.current_state, rtol=1e-10,
                                  atol=1e-14)
        for rule, out in (({}, "new"), ({"max_piece_s": np.inf}, "old")):
            x = motion_vibration(ROBOT, 0.02, move.profile, req.current_state, **rule).final
            err = float(np.sum(tm.mode_tip[0] * modal_amplitudes(tm, 0.02, x - ref)[0] * decay))
            if out == "new":
                worst = max(worst, err / tol)
            else:
                worst_old = max(worst_old, err / tol)
    assert worst < 5e-3
    assert worst_old > 4 * worst  # the test can tell the two rules apart


def test_transition_maps_departure_states():
    """final(x0') = final(x0) + transition (x0' - x0): the model is linear in the state."""
    qa, qb = np.array([0.2, -0.9, 1.5]), np.array([0.6, -0.5, 1.2])
    p = ruckig_profile(qa, qb, LIM.velocity, LIM.acceleration, LIM.jerk)
    a = motion_vibration(ROBOT, 0.03, p, X0)
    other = np.r_[-3e-5, 1e-5, 0.0, 2e-3, 0.0, 5e-4]
    b = motion_vibration(ROBOT, 0.03, p, other)
    np.testing.assert_allclose(b.final, a.final + a.transition @ (other - X0),
                               rtol=1e-9, atol=1e-15)


def test_at_matches_the_boundaries_and_a_rest_is_free_vibration():
    q = np.array([0.3, -0.6, 1.4])
    rest = Profile(np.array([0.0, 0.3]), np.array([q, q]), np.zeros((2, 3)), np.zeros((2, 3)),
                   np.zeros((1, 3)))
    vib = motion_vibration(ROBOT, 0.02, rest, X0)
    tm = pose_modes(ROBOT, q)
    part = tm.participation[0]
    t = np.array([0.0, 0.05, 0.1234, 0.3])
    sig, om = 0.02 * tm.omega[0], tm.omega[0]
    x, v = free_vibration(part @ X0[:3], part @ X0[3:], om, sig, om * np.sqrt(1 - 0.02**2),
                          t[:, None])
    np.testing.assert_allclose(vib.at(t)[:, :3], x @ tm.shapes[0].T, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(free_transition(tm, 0.02, [0.3])[0] @ X0, vib.final,
                               rtol=1e-9, atol=1e-15)
    moving = motion_vibration(ROBOT, 0.02, ruckig_profile(
        q, q + [0.1, 0.07, -0.05], LIM.velocity, LIM.acceleration, LIM.jerk), X0)
    np.testing.assert_allclose(moving.at(moving.t), moving.x, rtol=1e-9, atol=1e-14)


def test_recoil_pushes_the_tool_point_back_against_the_gun():
    """MODEL.md: the force on the arm is -e F. During the first pulse the tool point moves
    against e; with the first round's +e F it moved along e (this test fails under it)."""
    q = np.array([0.4, -0.5, 1.3])
    e = np.array([1.0, 0.0, 0.0])
    gun = Gun(direction=e)
    t = np.linspace(2e-4, 1.5e-3, 5)  # inside the first 2 ms half-sine
    _, _, tip = impact_deflection(ROBOT, q, t, gun)
    assert np.all(tip @ e < 0)
    # static check: K d = -J^T e F gives J d . e < 0 as well (the springs carry the recoil)
    jac = jacobian(ROBOT, q[None])[0]
    d_static = np.linalg.solve(np.diag(ROBOT.stiffness), -jac.T @ e * gun.force_n)
    assert (jac @ d_static) @ e < 0
    # the ringing a rivet leaves flips with the sign of e
    d1, v1 = impact_end_state(ROBOT, q[None], gun, e)
    d2, v2 = impact_end_state(ROBOT, q[None], gun, -e)
    np.testing.assert_allclose(d1, -d2, rtol=1e-12, atol=0)


def test_mapped_mass_and_jacobian_equal_the_numpy_ones():
    from dynamics.kinematics import jacobian as np_jacobian  # noqa: PLC0415
    from dynamics.rigid_body import mass_and_jacobian, mass_matrix  # noqa: PLC0415

    q = np.random.default_rng(2).uniform(-2.5, 2.5, size=(9, 3))
    mass, jac = mass_and_jacobian(ROBOT, q)
    np.testing.assert_allclose(mass, mass_matrix(ROBOT, q), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jac, np_jacobian(ROBOT, q), rtol=1e-12, atol=1e-12)


def test_ordered_product_is_the_sequential_product():
    from dynamics.propagation import ordered_product

    rng = np.random.default_rng(11)
    for m in (0, 1, 2, 3, 7, 16, 49):
        a = np.eye(6) + 0.4 * rng.normal(size=(m, 6, 6))
        ref = np.eye(6)
        for k in range(m):
            ref = a[k] @ ref
        np.testing.assert_allclose(ordered_product(a), ref, rtol=1e-13, atol=1e-13 * abs(ref).max())
