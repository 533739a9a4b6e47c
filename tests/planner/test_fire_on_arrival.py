"""Moves that start in a rivet's ringing, and a plan's poses: what the cell gets."""

from dataclasses import replace

import numpy as np
import pytest

from dynamics.impact import Gun
from dynamics.propagation import pose_modes, tip_envelope
from dynamics.reference import rk_motion_vibration
from dynamics.response import impact_end_state
from dynamics.robot import paper_robot
from planner.motion import plan_move
from planner.motion.samples import ringing_hops
from planner.pattern import read_pattern
from planner.plan import plan
from planner.request import PlanOptions, PlanRequest

ROBOT = paper_robot()
TOL = 5e-5


def _check_against_scipy(move):
    """scipy's integration of the model of record (modes at q(t)) agrees with the move's
    arrival amplitude, and the envelope at the move's own fire time is below the tolerance."""
    req = move.request
    x = rk_motion_vibration(ROBOT, req.options.zeta, move.profile, req.current_state,
                            rtol=1e-9, atol=1e-14)
    tm = pose_modes(ROBOT, req.target_q)
    amp0 = float(tip_envelope(tm, req.options.zeta, x)[0])
    assert amp0 == pytest.approx(move.residual.tip_amplitude, rel=0.02, abs=1e-6)
    # the envelope sum_i |J phi_i| a_i e^{-sigma_i t} at the move's own fire time
    assert move.residual.envelope(move.settle_time(TOL)) <= TOL * (1 + 1e-6)


def test_ocp_moves_from_ringing_fire_below_the_tolerance_under_the_model_of_record():
    """Seeded moves from ringing states: the OCP is ready far sooner than ruckig-and-wait, and
    at its fire time (arrival + the plan's wait) scipy's integration of the model of record
    (modes at q(t)) puts the tip envelope below the tolerance."""
    reqs = ringing_hops(ROBOT, 8, seed=3)
    ocp_ready, rk_ready = [], []
    for req in reqs:
        m = plan_move(req, "ocp")
        rk = plan_move(req, "ruckig")
        ocp_ready.append(m.ready_time(TOL))
        rk_ready.append(rk.ready_time(TOL))
        _check_against_scipy(m)
    assert np.median(ocp_ready) < 0.5 * np.median(rk_ready)


@pytest.mark.parametrize("example", ["examples/curved_panel.json", "examples/flat_panel.json"])
def test_holes_q_and_branch_are_the_pose_riveted_at(example):
    pattern = read_pattern(example)
    n = 40
    pattern = replace(pattern, holes=pattern.holes[:n])
    res = plan(PlanRequest.for_robot(ROBOT, pattern, options=PlanOptions(timing="ruckig")),
               ROBOT)
    _assert_poses_agree(res)


def test_holes_q_agree_on_random_patterns():
    from dynamics.kinematics import fk  # noqa: PLC0415

    rng = np.random.default_rng(11)
    for _ in range(3):
        q = rng.uniform([-2.5, -1.2, 0.3], [2.5, 0.4, 2.2], size=(12, 3))
        pts = fk(ROBOT, q)
        holes = [{"id": f"h{i}", "position": p.tolist()} for i, p in enumerate(pts)]
        from planner.pattern import pattern_from_dict  # noqa: PLC0415

        pattern = pattern_from_dict({"holes": holes})
        opts = PlanOptions(timing="ruckig", reject_unsuitable=False)
        res = plan(PlanRequest.for_robot(ROBOT, pattern, options=opts), ROBOT)
        _assert_poses_agree(res)


def _assert_poses_agree(res):
    traj = res.trajectory
    for h in res.holes:
        q_rivet = traj.evaluate(np.array([0.5 * (h.fire_s + h.departure_s)]))[0][0]
        np.testing.assert_allclose(h.verdict.q, q_rivet, atol=1e-9)
        alts = dict(h.verdict.alternatives)
        np.testing.assert_allclose(alts[h.verdict.branch], q_rivet, atol=1e-9)


def test_replay_reproduces_the_plan_and_robust_plans_fire_below_every_firing_model():
    """The band's replay, given the nominal model, carries the plan's vibration exactly as
    the plan did (fire times and cycle); a robust plan's waits put every corner model below
    the tolerance at every first blow, and a nominal plan's do not."""
    from planner.band import Band, replay  # noqa: PLC0415
    from planner.trajectory import MoveSegment  # noqa: PLC0415

    pattern = read_pattern("examples/curved_panel.json")
    pattern = replace(pattern, holes=pattern.holes[:8])
    band = Band()
    results = {}
    for name, robust in (("nominal", None), ("robust", band)):
        res = plan(PlanRequest.for_robot(ROBOT, pattern,
                                         options=PlanOptions(robust=robust)), ROBOT)
        moves = [s.move for s in res.trajectory.segments if isinstance(s, MoveSegment)]
        configs = np.array([h.verdict.q for h in res.holes])
        dirs = np.array([h.verdict.push_direction for h in res.holes])
        waits = np.array([h.fire_s - h.arrival_s for h in res.holes])
        zetas, stiff = band.firing_models(ROBOT, pattern.gun.damping_ratio)
        results[name] = replay(ROBOT, moves, configs, dirs, pattern.gun, zetas, stiff, TOL,
                               waits)
        if name == "nominal":
            own = replay(ROBOT, moves, configs, dirs, pattern.gun, zetas[:1], stiff[:1], TOL)
            np.testing.assert_allclose(own.settle_s, waits, atol=1e-9)
            assert own.cycle_s == pytest.approx(res.summary.cycle_time_s, rel=1e-12)
    assert np.all(results["robust"].envelope_at_fire <= TOL * (1 + 1e-6))
    assert np.any(results["nominal"].envelope_at_fire > TOL)


def test_robust_moves_bound_the_residual_in_the_band_models_and_beat_nominal_off_model():
    """A robust move (a band covering +-5 % natural frequency) from each band model's own
    ringing: at its band_wait_s scipy's model of record puts every one of its models below
    the tolerance, and under the band-edge models its ready-to-fire time is shorter than the
    nominal OCP's (whose cancellation has the wrong phase there)."""
    from dynamics.response import residual_from_state, target_modes  # noqa: PLC0415
    from planner.band import Band  # noqa: PLC0415

    band = Band(stiffness_rel=1.05**2 - 1)
    zetas, stiff = band.ocp_models(ROBOT)
    e = Gun().push_direction()
    robust_ready, nominal_ready = [], []
    for req in ringing_hops(ROBOT, 4, seed=11):
        def ringing(k, q=req.current_q):
            d, dd = impact_end_state(replace(ROBOT, stiffness=k), q[None], Gun(), e)
            return np.r_[d[0], dd[0]]

        req = replace(req, current_state=ringing(ROBOT.stiffness), band=band,
                      band_states=np.array([ringing(k) for k in stiff]))
        rob = plan_move(req, "ocp")
        nom = plan_move(replace(req, band=None), "ocp")
        assert rob.info["band_models"] == 3
        z_all = np.r_[req.options.zeta, zetas]
        k_all = np.vstack([ROBOT.stiffness, stiff])
        x0_all = np.vstack([req.current_state, req.band_states])
        for move, out in ((rob, robust_ready), (nom, nominal_ready)):
            x_all = rk_motion_vibration(ROBOT, z_all, move.profile, x0_all, stiffness=k_all,
                                        rtol=1e-9, atol=1e-14)  # every model at once
            for i, (z, k, x) in enumerate(zip(z_all, k_all, x_all, strict=True)):
                tm = target_modes(replace(ROBOT, stiffness=k), req.target_q)
                arr = residual_from_state(tm, float(z), tm.participation @ x[:3],
                                          tm.participation @ x[3:])
                if move is rob:  # scipy against the piecewise-frozen model: ~1 %
                    assert float(arr.envelope(rob.info["band_wait_s"])) <= TOL * 1.02
                if i > 0:
                    out.append(move.duration + arr.settle_time(TOL))
    assert np.median(robust_ready) < np.median(nominal_ready)


def test_the_fine_lp_move_fires_sooner_and_below_the_tolerance_under_scipy():
    """On the flat example's legs (mode 3 rung up near the blows' second harmonic) the OCP
    waits; its finer LP move fires sooner, holds the limits (the validator passed it), and
    at its fire time scipy's model of record is below the tolerance."""
    from planner.motion import OcpBackend  # noqa: PLC0415
    from planner.trajectory import MoveSegment  # noqa: PLC0415

    pattern = read_pattern("examples/flat_panel.json")
    res = plan(PlanRequest.for_robot(ROBOT, replace(pattern, holes=pattern.holes[:20])), ROBOT)
    segs = [s for s in res.trajectory.segments if isinstance(s, MoveSegment)]
    coarse_b, fine_b = OcpBackend(fire_lp=False), OcpBackend()
    gains = []
    for seg in segs[1:len(res.holes)]:
        req = replace(seg.move.request, current_state=seg.departure_state)
        coarse, fine = plan_move(req, coarse_b), plan_move(req, fine_b)
        assert fine.ready_time(TOL) <= coarse.ready_time(TOL) + 1e-12
        if fine.status != "optimal_fine":
            continue
        gains.append(coarse.ready_time(TOL) - fine.ready_time(TOL))
        _check_against_scipy(fine)
    assert len(gains) >= 3 and np.median(gains) > 0.02


def test_the_fine_lp_comes_before_a_model_round_when_the_nlp_planned_to_wait():
    """A torque-limited hop from a ringing (seed 3, hop 11) whose NLP move arrives above its
    planned residual and planned a wait: without the LP the OCP corrects its model and solves
    again; with it the LP's move (validated) fires sooner than the NLP planned, so no model
    round is solved, and scipy's model of record is below the tolerance at its fire time."""
    from planner.motion import OcpBackend  # noqa: PLC0415

    req = ringing_hops(ROBOT, 12, seed=3)[11]
    coarse = plan_move(req, OcpBackend(fire_lp=False))
    fine = plan_move(req, OcpBackend())
    assert coarse.info.get("model_rounds", 0) >= 1 and coarse.info["torque_mode"] == "linear"
    assert fine.status == "optimal_fine" and "model_rounds" not in fine.info
    planned = fine.info["time_ratio"] * fine.info["t_ruckig_s"] + fine.info["wait_nlp_s"]
    assert fine.info["wait_nlp_s"] > 0.05
    assert fine.ready_time(TOL) <= planned
    assert fine.ready_time(TOL) < coarse.ready_time(TOL)
    _check_against_scipy(fine)


def test_a_torque_stage_move_the_validator_refuses_is_not_refined_before_the_next_round():
    """The service bench's 10-hole plan's second leg (its departure state as the plan carried
    it): the linear torque stage's NLP move, after its model rounds, still waits 0.65 s and
    breaks a torque limit. Refined before validation, the LP's move fired at 0.70 s; the
    stage's next round (the margin widened) fires at 0.32 s, and the OCP must not do worse."""
    from planner.motion import MoveOptions, MoveRequest, OcpBackend  # noqa: PLC0415

    req = MoveRequest(
        ROBOT, np.array([-0.323578705924894, -0.7480849491497485, 0.8284075807780744]),
        np.array([0.0, -0.8598860412830867, 1.0183161860697671]), ROBOT.limits,
        MoveOptions(zeta=0.02, settle_tolerance_m=TOL, vibration_weight_s=0.005),
        current_state=np.array([-8.329927070642192e-05, -0.00017108639885197972,
                                0.0005562316845878953, 0.02911638006770714,
                                0.03891683466028316, -0.05628125776874373]))
    coarse = plan_move(req, OcpBackend(fire_lp=False))
    fine = plan_move(req, OcpBackend())
    assert coarse.info["torque_mode"] == "linear" and coarse.ready_time(TOL) < 0.4
    assert fine.ready_time(TOL) <= coarse.ready_time(TOL) + 1e-12


def test_the_fine_lp_search_is_bounded_for_a_tiny_move_from_a_ringing(monkeypatch):
    """A 1e-9 rad move lasts milliseconds but waits ~0.1 s for the ringing: the LP search
    over move times stays bounded (it once ran thousands of LPs), and the move it returns
    fires no later than the OCP's and below the tolerance."""
    from planner.motion import OcpBackend, fire_lp  # noqa: PLC0415

    calls = []
    real = fire_lp._Lp.solve
    monkeypatch.setattr(fire_lp._Lp, "solve",
                        lambda self, *a, **k: calls.append(1) or real(self, *a, **k))
    base = ringing_hops(ROBOT, 1, seed=5)[0]
    req = replace(base, target_q=base.current_q + 1e-9)
    coarse = plan_move(req, OcpBackend(fire_lp=False))
    fine = plan_move(req, OcpBackend())
    cap = fire_lp.COARSE_POINTS + 2 * fire_lp.PASSES * (3 * fire_lp.FINE + 2)
    assert 0 < len(calls) <= cap
    assert fine.ready_time(TOL) <= coarse.ready_time(TOL) + 1e-12
    assert fine.residual.envelope(fine.settle_time(TOL)) <= TOL * (1 + 1e-6)


def test_the_firing_models_are_the_corners_then_the_inner_grid_at_the_lowest_damping():
    from planner.band import Band  # noqa: PLC0415

    band = Band(stiffness_rel=(0.05, 0.08, 0.02), zeta_min=0.012, zeta_max=0.03)
    cz, ck = band.corners(ROBOT, 0.02)
    zetas, stiff = band.firing_models(ROBOT, 0.02)
    assert zetas.shape == (36,) and stiff.shape == (36, 3)
    np.testing.assert_array_equal(zetas[:17], cz)  # the OCP's edge models index the corners
    np.testing.assert_array_equal(stiff[:17], ck)
    assert np.all(zetas[17:] == 0.012)
    rel = stiff[17:] / ROBOT.stiffness - 1.0
    steps = np.round(rel / np.array([0.05, 0.08, 0.02])).astype(int)
    np.testing.assert_allclose(rel, steps * np.array([0.05, 0.08, 0.02]), atol=1e-12)
    grid = {tuple(s) for s in steps}
    assert len(grid) == 19 and all(0 in s for s in grid)  # 27 grid points less the 8 corners
