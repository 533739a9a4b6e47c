"""The ruckig backend: time-optimal under velocity, acceleration and jerk (ruckig's own duration
is the independent answer), torque held by time scaling, every move through the validator."""

from __future__ import annotations

import numpy as np
import pytest
import ruckig

from dynamics.robot import Limits
from planner.errors import InfeasibleMotionError, LimitViolation
from planner.motion import MoveRequest, RuckigBackend, plan_move
from planner.motion.ruckig_backend import ruckig_profile, torque_time_scale
from planner.validate import validate_trajectory
from tests.planner.test_motion_support import (
    ROBOT,
    assert_valid,
    plan_all,
    random_requests,
    torque_heavy_request,
)


def ruckig_duration(req: MoveRequest) -> float:
    otg, inp, traj = ruckig.Ruckig(3), ruckig.InputParameter(3), ruckig.Trajectory(3)
    inp.current_position, inp.target_position = req.current_q.tolist(), req.target_q.tolist()
    lim = req.limits
    inp.max_velocity = lim.velocity.tolist()
    inp.max_acceleration = lim.acceleration.tolist()
    inp.max_jerk = lim.jerk.tolist()
    otg.calculate(inp, traj)
    return traj.duration


@pytest.mark.parametrize("group", range(4))
def test_1000_random_moves_hold_every_limit(group):
    reqs = random_requests(1000, seed=11)[group * 250 : (group + 1) * 250]
    moves = plan_all(RuckigBackend(), reqs)
    assert_valid(moves)
    for req, m in zip(reqs, moves, strict=True):
        t_opt = ruckig_duration(req)
        if m.status == "optimal":
            assert m.duration == pytest.approx(t_opt, rel=1e-12, abs=1e-15)
        else:  # slowed down just enough for torque
            assert m.status.startswith("time_scaled_for_torque")
            k = m.info["time_scale"]
            assert m.duration == pytest.approx(k * t_opt, rel=1e-12)
            assert 1.0 < k < 3.0


def test_torque_breaking_move_is_scaled_or_refused():
    req = torque_heavy_request()
    lim = req.limits
    raw = ruckig_profile(req.current_q, req.target_q, lim.velocity, lim.acceleration, lim.jerk)
    report = validate_trajectory(raw, ROBOT, lim, req.current_q, req.target_q)
    assert {v.kind for v in report.violations} == {"torque"}
    with pytest.raises(LimitViolation, match="ruckig move breaks limits: torque") as info:
        RuckigBackend(torque="raise").plan(req)
    assert MoveRequest.from_json(info.value.request_json).to_json() == req.to_json()
    move = RuckigBackend().plan(req)
    assert move.status.startswith("time_scaled_for_torque")
    k = move.info["time_scale"]
    assert move.duration == pytest.approx(k * raw.duration)
    # just enough: 1 % less slowing down breaks the torque limit again
    almost = raw.time_scaled(k / 1.01)
    assert not validate_trajectory(almost, ROBOT, lim, req.current_q, req.target_q).ok
    assert torque_time_scale(ROBOT, lim, move.profile) == 1.0


def test_gravity_beyond_the_torque_limit_is_a_typed_error():
    values = ROBOT.limits.to_dict()
    values["torque"] = [150.0, 20.0, 90.0]  # joint 2 cannot even hold the arm up
    req = MoveRequest(ROBOT, [0.0, -0.7, 1.4], [0.1, -0.6, 1.3], Limits(**values))
    for name in ("ruckig", "toppra", "ocp", "zvd", "ruckig_jerk"):
        match = r"gravity torque .* exceeds the joint 2 limit"
        with pytest.raises(InfeasibleMotionError, match=match):
            plan_move(req, name)


def test_tiny_and_one_joint_moves():
    a = np.array([0.2, -0.6, 1.3])
    for b in (a + [1e-9, 0, 0], a + 1e-9, a + [0, 0.3, 0], a):
        move = RuckigBackend().plan(MoveRequest(ROBOT, a, b))
        assert_valid([move])
        assert move.duration <= 0.5
