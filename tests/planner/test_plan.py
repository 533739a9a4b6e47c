import json
from pathlib import Path

import numpy as np
import pytest

from dynamics.kinematics import fk
from dynamics.rigid_body import gravity
from dynamics.robot import paper_robot
from planner.errors import InfeasibleMotionError, UnreachableError
from planner.pattern import pattern_from_dict
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest

ROBOT = paper_robot()
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _example(name):
    return pattern_from_dict(json.loads((EXAMPLES / name).read_text()))


def _small(points, normal=(1.0, 0.0, 0.0)):
    return pattern_from_dict({"holes": [
        {"id": f"h{i}", "position": list(p), "normal": list(normal)} for i, p in enumerate(points)
    ]})


@pytest.fixture(scope="module", params=["flat_panel.json", "curved_panel.json"])
def example_plan(request):
    req = PlanRequest.for_robot(ROBOT, _example(request.param),
                                options=PlanOptions(timing="toppra"))
    res = plan(req, ROBOT)
    return req, res, res.trajectory.sample(1000)


def test_order_and_rejected_are_exactly_the_holes(example_plan):
    req, res, tr = example_plan
    ids = list(req.pattern.ids)
    got = list(res.order) + [r.id for r in res.rejected]
    assert sorted(got) == sorted(ids) and len(got) == len(set(got))
    assert res.summary.n_planned + res.summary.n_rejected == len(ids)
    assert all(r.reason for r in res.rejected)


def test_arm_is_at_each_hole_on_every_rivet_sample(example_plan):
    _, res, tr = example_plan
    rivet = tr.phase == "rivet"
    assert rivet.any() and ((tr.hole >= 0) == rivet).all()
    targets = np.array([h.verdict.position_base for h in res.holes])
    err = np.linalg.norm(fk(ROBOT, tr.q[rivet]) - targets[tr.hole[rivet]], axis=1)
    assert err.max() < 1e-9
    assert np.abs(tr.qd[rivet]).max() == 0.0


def test_torque_channels(example_plan):
    _, res, tr = example_plan
    np.testing.assert_array_equal(tr.tau_total, tr.tau_rigid + tr.tau_impact)
    np.testing.assert_allclose(tr.tau_gravity, gravity(ROBOT, tr.q), atol=1e-12)
    assert np.abs(tr.tau_impact[tr.phase == "move"]).max() == 0.0
    assert (np.abs(tr.tau_rigid) <= res.request.limits.torque * (1 + 1e-9)).all()


def test_channels_are_continuous(example_plan):
    """Between samples dt apart no channel jumps more than its derivative's bound allows."""
    req, res, tr = example_plan
    dt = np.diff(tr.t)[:, None]
    lim = req.limits
    assert (np.abs(np.diff(tr.q, axis=0)) <= lim.velocity * dt * (1 + 1e-6)).all()
    assert (np.abs(np.diff(tr.qd, axis=0)) <= lim.acceleration * dt * (1 + 1e-6)).all()
    assert (np.abs(np.diff(tr.qdd, axis=0)) <= lim.jerk * dt * (1 + 1e-6)).all()
    # deflection: the flexible joints' lag never jumps (its rate is bounded by omega * |delta|)
    rate = np.abs(np.diff(tr.deflection, axis=0)) / dt
    bound = 2 * np.pi * 250 * np.abs(tr.deflection).max(axis=0) * 1.5
    assert (rate <= bound).all()


def test_findings_i_and_ii_hold_on_the_example_plans(example_plan):
    """(i) without the impact, gravity dominates the driving torque (joints 2, 3: joint 1 turns
    about the vertical and carries no gravity torque); (ii) the impact torque dominates."""
    _, res, tr = example_plan
    inertial = tr.tau_rigid - tr.tau_gravity
    rms = lambda x: np.sqrt((x**2).mean(axis=0))  # noqa: E731
    assert (rms(tr.tau_gravity)[1:] > rms(inertial)[1:]).all()
    assert np.abs(tr.tau_gravity[:, 0]).max() < 1e-9
    # the impact torque at the peak of a blow, J^T e F0, against the rigid torque
    imp = res.summary.max_abs_torque_nm
    assert (imp > np.abs(tr.tau_rigid).max(axis=0)).all()


def test_one_and_two_hole_plans_and_return_to_start():
    for pts in ([[0.7, 0.0, 0.0]], [[0.7, 0.0, 0.0], [0.7, 0.025, 0.0]]):
        req = PlanRequest.for_robot(ROBOT, _small(pts), options=PlanOptions(
            timing="ruckig", return_to_start=True))
        res = plan(req, ROBOT)
        assert len(res.order) == len(pts)
        tr = res.trajectory.sample(100)
        np.testing.assert_allclose(tr.q[-1], ROBOT.home, atol=1e-12)
        np.testing.assert_allclose(tr.q[0], ROBOT.home, atol=1e-12)


def test_unusable_holes_are_rejected_and_all_unusable_fails():
    req = PlanRequest.for_robot(ROBOT, _small([[0.7, 0.0, 0.0], [1.5, 0.0, 0.0]]),
                                options=PlanOptions(timing="ruckig"))
    res = plan(req, ROBOT)
    assert res.order == ("h0",) and res.rejected[0].id == "h1"
    assert "beyond the reach" in res.rejected[0].reason
    with pytest.raises(UnreachableError, match=r"none of the 2 holes can be riveted: h0: beyond"):
        plan(PlanRequest.for_robot(ROBOT, _small([[1.5, 0, 0], [2.0, 0, 0]]),
                                   options=PlanOptions(timing="ruckig")), ROBOT)


def test_limits_no_move_can_hold_fail_with_a_typed_error():
    weak = ROBOT.limits.to_dict()
    weak["torque"] = [150.0, 5.0, 90.0]  # below gravity at every pose in front
    from dynamics.robot import Limits

    req = PlanRequest(pattern=_small([[0.7, 0.0, 0.0]]), limits=Limits(**weak),
                      start_q=ROBOT.home, options=PlanOptions(timing="ruckig"))
    with pytest.raises(InfeasibleMotionError, match="gravity torque"):
        plan(req, ROBOT)


def test_ocp_plan_arrives_quieter_than_ruckig():
    obj = json.loads((EXAMPLES / "flat_panel.json").read_text())
    obj["holes"] = obj["holes"][100:130]
    pattern = pattern_from_dict(obj)
    res = {t: plan(PlanRequest.for_robot(ROBOT, pattern, options=PlanOptions(
        timing=t, ordering="as_given")), ROBOT) for t in ("ocp", "ruckig")}
    assert res["ocp"].order == res["ruckig"].order == pattern.ids
    ocp = np.array([h.residual_tip_m for h in res["ocp"].holes])
    rk = np.array([h.residual_tip_m for h in res["ruckig"].holes])
    assert np.median(ocp) < np.median(rk)
    assert res["ocp"].summary.cycle_time_s < res["ruckig"].summary.cycle_time_s
    assert {h.move_backend for h in res["ocp"].holes} <= {"ocp", "ruckig"}


class _NoStaticHints:
    """The plan's trajectory without its `static_intervals`: the validator samples every dwell
    on its full uniform grid."""

    def __init__(self, traj):
        self._traj = traj
        self.duration = traj.duration
        self.breakpoints = traj.breakpoints
        self.evaluate = traj.evaluate
        self.evaluate_left = traj.evaluate_left


def test_thinned_dwells_validate_like_the_full_grid(example_plan):
    from planner.validate import sample_times, validate_trajectory

    req, res, _ = example_plan
    traj = res.trajectory
    spans = traj.static_intervals
    assert spans.shape == (len(res.holes), 2)
    t = sample_times(traj, 1e-2)
    full = sample_times(_NoStaticHints(traj), 1e-2)
    # the uniform grid's points inside the dwells are gone (the dwells are most of the cycle)
    dwelling = float(np.sum(spans[:, 1] - spans[:, 0]))
    assert dwelling > 0.5 * traj.duration
    assert full.size - t.size > 0.9 * dwelling / 1e-2 - 3 * len(spans)
    # grid points inside a dwell are gone; its ends and midpoint stay
    k = np.searchsorted(spans[:, 0], t, side="right") - 1
    inside = (k >= 0) & (t > spans[k, 0]) & (t < spans[k, 1])
    assert np.isin(spans.mean(axis=1), t[inside]).all()
    assert inside.sum() == len(spans)
    assert np.isin(spans.ravel(), t).all()
    a = validate_trajectory(traj, ROBOT, req.limits, max_step_s=1e-2)
    b = validate_trajectory(_NoStaticHints(traj), ROBOT, req.limits, max_step_s=1e-2)
    assert a.ok and b.ok
    assert a.peak_ratio.keys() == b.peak_ratio.keys()
    for kind, r in a.peak_ratio.items():
        assert r == pytest.approx(b.peak_ratio[kind], rel=1e-9, abs=1e-12)


def test_the_chain_the_check_carried_is_the_settle_chain_of_the_plans_moves():
    """A nominal OCP plan keeps the states its re-plan check carried leg by leg: they are,
    bit for bit, `settle_chain`'s from the plan's own moves."""
    from dataclasses import replace as dc_replace

    from planner.settle_chain import blow_ringing, settle_chain
    from planner.trajectory import DwellSegment, MoveSegment

    pattern = _example("flat_panel.json")
    res = plan(PlanRequest.for_robot(ROBOT, dc_replace(pattern, holes=pattern.holes[:12])),
               ROBOT)
    segs = res.trajectory.segments
    moves = [s for s in segs if isinstance(s, MoveSegment)]
    dwells = [s for s in segs if isinstance(s, DwellSegment)]
    gun = pattern.gun
    ringing = blow_ringing(ROBOT, [h.verdict for h in res.holes],
                           [h.verdict.q for h in res.holes], gun)
    chain = settle_chain([s.move for s in moves], [s.target for s in moves], ringing, gun,
                         res.request.options.settle_tolerance_m)
    assert len(chain.departures) == len(moves) and len(chain.settle_s) == len(dwells)
    for seg, x in zip(moves, chain.departures, strict=True):
        np.testing.assert_array_equal(seg.departure_state, x)
    assert [d.settle_s for d in dwells] == chain.settle_s
    assert [h.residual_tip_m for h in res.holes] == [a.tip_amplitude for a in chain.arrivals]
