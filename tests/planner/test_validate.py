"""planner.validate: every kind of violation is found, clean moves pass, failures replay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.rigid_body import gravity
from dynamics.robot import Limits, paper_robot
from planner.errors import LimitViolation
from planner.motion.move import Move, Profile, residual_of
from planner.motion.request import MoveRequest
from planner.motion.ruckig_backend import ruckig_profile
from planner.validate import (
    check_move,
    sample_times,
    validate_move,
    validate_trajectory,
)

ROBOT = paper_robot()
Q0 = np.array([0.1, -0.7, 1.4])
Q1 = np.array([0.15, -0.65, 1.35])


def one_segment(q0, qd0, qdd0, jerk, h) -> Profile:
    """A single constant-jerk segment of length h from (q0, qd0, qdd0), each shape (3,)."""
    q0, qd0, qdd0, jerk = (np.asarray(v, float) for v in (q0, qd0, qdd0, jerk))
    q1 = q0 + qd0 * h + qdd0 * h**2 / 2 + jerk * h**3 / 6
    qd1 = qd0 + qdd0 * h + jerk * h**2 / 2
    qdd1 = qdd0 + jerk * h
    return Profile(np.array([0.0, h]), np.stack([q0, q1]), np.stack([qd0, qd1]),
                   np.stack([qdd0, qdd1]), jerk[None, :])


def ruckig_move(limits: Limits | None = None) -> Profile:
    lim = limits or ROBOT.limits
    return ruckig_profile(Q0, Q1, lim.velocity, lim.acceleration, lim.jerk)


def kinds(report) -> set[tuple[str, int]]:
    return {(v.kind, v.joint) for v in report.violations}


def test_clean_ruckig_move_passes_with_limits_reached():
    prof = ruckig_move()
    report = validate_trajectory(prof, ROBOT, ROBOT.limits, Q0, Q1)
    assert report.ok, report.message()
    assert report.peak_ratio["jerk"] == pytest.approx(1.0, abs=1e-12)
    assert report.n_samples >= 401


def test_velocity_peak_between_uniform_samples_is_found_exactly():
    # qdd crosses zero at t* = 0.0123456 s, where qd peaks: v* = qd0 + qdd0^2 / (2 |j|)
    qdd0, j = 3.0, -3.0 / 0.0123456
    prof = one_segment(Q0, [1.0, 0, 0], [qdd0, 0, 0], [j, 0, 0], 0.05)
    v_peak = 1.0 + qdd0**2 / (2 * abs(j))
    lim = Limits(np.array([v_peak * (1 - 1e-7), 9, 9]), np.full(3, 100.0),
                 np.full(3, 1e4), np.full(3, 1e4))
    report = validate_trajectory(prof, ROBOT, lim)
    vel = [v for v in report.violations if v.kind == "velocity"]
    assert len(vel) == 1 and vel[0].joint == 0
    assert vel[0].value == pytest.approx(v_peak, rel=1e-12)
    assert vel[0].time_s == pytest.approx(0.0123456, rel=1e-9)
    assert t_in(sample_times(prof), 0.0123456)


def t_in(times, t):
    return np.any(np.abs(times - t) < 1e-12)


@pytest.mark.parametrize("name", ["velocity", "acceleration", "jerk", "torque"])
def test_each_limit_is_reported_on_the_joint_that_breaks_it(name):
    prof = ruckig_move()
    _, qd, qdd, jerk = prof.evaluate(sample_times(prof))
    from dynamics.rigid_body import inverse_dynamics

    q = prof.evaluate(sample_times(prof))[0]
    peaks = {
        "velocity": np.abs(qd).max(0),
        "acceleration": np.abs(qdd).max(0),
        "jerk": np.abs(jerk).max(0),
        "torque": np.abs(inverse_dynamics(ROBOT, q, qd, qdd)).max(0),
    }
    values = ROBOT.limits.to_dict()
    joint = 1
    tight = np.array(values[name], float)
    tight[joint] = peaks[name][joint] * (1 - 1e-6)
    values[name] = tight
    report = validate_trajectory(prof, ROBOT, Limits(**values), Q0, Q1)
    assert (name, joint) in kinds(report)
    assert all(v.kind == name for v in report.violations)
    worst = report.worst()
    assert worst.excess == pytest.approx(1e-6, rel=1e-3)


def test_relative_slack_is_one_in_a_billion():
    prof = ruckig_move()
    _, qd, _, _ = prof.evaluate(sample_times(prof))
    peak = np.abs(qd).max(0)
    values = ROBOT.limits.to_dict()
    values["velocity"] = peak * (1 - 1e-10)  # exceeded by 1e-10 relative: tolerated
    assert validate_trajectory(prof, ROBOT, Limits(**values), Q0, Q1).ok
    values["velocity"] = peak * (1 - 1e-8)  # by 1e-8: a violation
    assert not validate_trajectory(prof, ROBOT, Limits(**values), Q0, Q1).ok


def test_start_end_and_rest_errors():
    prof = ruckig_move()
    report = validate_trajectory(prof, ROBOT, ROBOT.limits, Q0 + [0, 1e-6, 0], Q1)
    assert kinds(report) == {("start", 1)}
    report = validate_trajectory(prof, ROBOT, ROBOT.limits, Q0, Q1 - [0, 0, 1e-6])
    assert kinds(report) == {("end", 2)}
    moving = one_segment(Q0, [0.5, 0, 0], [0, 0, 0], [0, 0, 0], 0.1)  # never at rest
    report = validate_trajectory(moving, ROBOT, ROBOT.limits)
    found = {(v.kind, v.quantity) for v in report.violations}
    assert ("start", "qd") in found and ("end", "qd") in found


def test_discontinuity_at_a_breakpoint():
    prof = ruckig_move()
    q = prof.q.copy()
    k = len(prof.knots) // 2
    q[k:, 2] += 1e-6  # a step of 1 urad in joint 3 (the end moves with it)
    broken = Profile(prof.knots, q, prof.qd, prof.qdd, prof.jerk)
    report = validate_trajectory(broken, ROBOT, ROBOT.limits, Q0, Q1 + [0, 0, 1e-6])
    disc = [v for v in report.violations if v.kind == "discontinuity"]
    assert len(disc) == 1
    assert (disc[0].quantity, disc[0].joint) == ("q", 2)
    assert disc[0].time_s == pytest.approx(prof.knots[k])
    assert disc[0].value == pytest.approx(1e-6, rel=1e-6)


def test_discontinuity_without_left_limits_uses_a_tiny_step():
    prof = ruckig_move()
    qd = prof.qd.copy()
    k = len(prof.knots) // 2
    qd[k, 0] += 1e-3

    class Bare:  # a trajectory with breakpoints but no evaluate_left
        duration = prof.duration
        breakpoints = prof.knots
        evaluate = Profile(prof.knots, prof.q, qd, prof.qdd, prof.jerk).evaluate

    report = validate_trajectory(Bare(), ROBOT, ROBOT.limits, Q0, Q1)
    disc = {(v.kind, v.quantity, v.joint) for v in report.violations}
    assert ("discontinuity", "qd", 0) in disc


def test_position_outside_the_joint_range():
    q_edge = np.array([ROBOT.joint_max[0] - 0.01, -0.7, 1.4])
    prof = one_segment(q_edge, [0.5, 0, 0], [0, 0, 0], [0, 0, 0], 0.1)
    report = validate_trajectory(prof, ROBOT, ROBOT.limits)
    pos = [v for v in report.violations if v.kind == "position"]
    assert len(pos) == 1 and pos[0].joint == 0
    assert pos[0].value == pytest.approx(q_edge[0] + 0.05)


def test_non_finite_values():
    prof = ruckig_move()
    q = prof.q.copy()
    q[1, 1] = np.nan
    report = validate_trajectory(Profile(prof.knots, q, prof.qd, prof.qdd, prof.jerk), ROBOT)
    assert [v.kind for v in report.violations] == ["nonfinite"]


def test_gravity_alone_breaks_torque_at_rest():
    q = np.array([0.0, 0.0, 0.0])  # stretched out horizontally: joint 2 carries the arm
    g = gravity(ROBOT, q)
    values = ROBOT.limits.to_dict()
    values["torque"] = [150.0, abs(g[1]) * 0.9, 90.0]
    rest = Profile(np.array([0.0, 0.1]), np.stack([q, q]), np.zeros((2, 3)),
                   np.zeros((2, 3)), np.zeros((1, 3)))
    report = validate_trajectory(rest, ROBOT, Limits(**values), q, q)
    assert kinds(report) == {("torque", 1)}


def test_check_move_raises_with_replayable_request():
    lim = ROBOT.limits
    values = lim.to_dict()
    values["jerk"] = [100.0, 100.0, 100.0]  # ruckig planned at 400: breaks the request's 100
    req = MoveRequest(ROBOT, Q0, Q1, Limits(**values))
    prof = ruckig_move(lim)
    move = Move(req, prof, "test", "made up", residual_of(req, prof))
    with pytest.raises(LimitViolation, match=r"test move breaks limits: jerk") as info:
        check_move(move)
    err = info.value
    replay = MoveRequest.from_json(err.request_json)
    assert replay.to_json() == req.to_json()
    assert np.array_equal(replay.limits.jerk, req.limits.jerk)
    assert err.details[-1]["request_json"] == err.request_json
    assert all(d["kind"] == "jerk" for d in err.details[:-1])
    assert validate_move(Move(MoveRequest(ROBOT, Q0, Q1), prof, "t", "s",
                              residual_of(req, prof))).ok


def test_negative_or_infinite_duration_is_reported():
    class Odd:
        duration = math.inf

        def evaluate(self, t):  # pragma: no cover - never called
            raise AssertionError

    report = validate_trajectory(Odd(), ROBOT)
    assert not report.ok and report.violations[0].kind == "nonfinite"




def _pinocchio_peaks(prof) -> np.ndarray:
    """max_t |tau_j(t)| of each joint, shape (3,), [N m]: Pinocchio's RNEA on a 20 us grid
    and the knots (where the torque has kinks), then scipy's bounded search around each
    joint's best point; independent of the validator's dynamics and search."""
    import pinocchio as pin  # noqa: PLC0415
    from scipy.optimize import minimize_scalar  # noqa: PLC0415

    from tests.dynamics.peers import pinocchio_model  # noqa: PLC0415

    model = pinocchio_model(ROBOT)
    data = model.createData()

    def torque(t: float) -> np.ndarray:
        q, qd, qdd, _ = (a[0] for a in prof.evaluate(np.array([t])))
        return np.abs(pin.rnea(model, data, q, qd, qdd))

    grid = np.union1d(np.arange(0.0, prof.duration, 2e-5), prof.knots)
    values = np.array([torque(t) for t in grid])
    peaks = values.max(0)
    for j, k in enumerate(np.argmax(values, axis=0)):
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        best = minimize_scalar(lambda t, j=j: -torque(t)[j], bounds=(lo, hi),
                               method="bounded", options={"xatol": 1e-12})
        peaks[j] = max(peaks[j], -float(best.fun))
    return peaks


def test_torque_peaks_between_samples_are_found_to_a_billionth_of_the_limit():
    """Seeded smooth moves as the OCP's (32 constant-jerk pieces, the least jerk to a random
    distance, rest to rest): the validator's torque peak of each joint is an independent
    one to 1e-10 of the limit, also where the 1 ms samples alone miss it by more than the
    1e-9 tolerance; a limit 1e-8 below that peak is a violation, 1e-10 below it is not."""
    from dynamics.rigid_body import inverse_dynamics  # noqa: PLC0415
    from planner.motion.ocp_problem import integrate, project_terminal  # noqa: PLC0415

    rng = np.random.default_rng(5)
    missed = 0
    for _ in range(4):
        q0 = rng.uniform([-1.0, -1.0, 0.6], [1.0, 0.0, 1.8])
        prof = integrate(q0, project_terminal(np.zeros((32, 3)), 0.015,
                                              rng.uniform(-1.0, 1.0, 3)), 0.015)
        q1 = prof.q[-1]
        sampled = np.abs(inverse_dynamics(ROBOT, *prof.evaluate(sample_times(prof))[:3]))
        peaks = _pinocchio_peaks(prof)
        missed += int(np.sum(sampled.max(0) < peaks * (1 - 1e-9)))
        for joint in range(3):
            values = {k: np.full(3, 1e9) for k in ("velocity", "acceleration", "jerk",
                                                    "torque")}  # only this joint's torque
            values["torque"][joint] = peaks[joint] / 0.97
            report = validate_trajectory(prof, ROBOT, Limits(**values), q0, q1)
            assert report.ok, report.message()
            assert report.peak_ratio["torque"] == pytest.approx(0.97, abs=1e-10)
            for rel, ok in ((1e-8, False), (1e-10, True)):
                values["torque"][joint] = peaks[joint] * (1 - rel)
                assert validate_trajectory(prof, ROBOT, Limits(**values), q0, q1).ok is ok
    assert missed >= 3  # of 12: peaks that the samples alone would miss
