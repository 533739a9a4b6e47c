"""planner.advice: placement against a brute force of exact verdicts and plan orderings, the
blow-rate sweep against a dense brute-force sweep, the resonance margin and the plan's warning,
the search region's typed errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from dynamics.impact import Gun
from dynamics.response import impact_response
from dynamics.robot import paper_robot
from dynamics.vibration_map import default_map
from planner.advice.blow_rate import RateSweep, advise_blow_rate
from planner.advice.placement import (
    PlacementWeights,
    advise_placement,
    frame_of,
    settle_estimate,
)
from planner.advice.region import RegionError, SearchRegion
from planner.errors import InvalidParameterError, TooLargeError
from planner.ordering import order_holes, plan_budget_s
from planner.pattern import pattern_from_dict
from planner.plan import plan
from planner.request import SETTLE_TOLERANCE_M, PlanOptions, PlanRequest
from planner.resonance import resonance_margin, resonance_warnings
from planner.suitability import Thresholds, assess_holes

ROBOT = paper_robot()
FACING_X = [0.0, math.pi / 2, 0.0]  # panel z (the normals) along base +x


def _panel(n_side=3, pitch=0.1, frame=(0.7, 0.0, 0.0), gun=None):
    holes = [{"id": f"h{i}-{j}", "position": [pitch * (i - (n_side - 1) / 2),
                                              pitch * (j - (n_side - 1) / 2), 0.0],
              "normal": [0.0, 0.0, 1.0]} for i in range(n_side) for j in range(n_side)]
    d = {"holes": holes, "frame": {"translation": list(frame), "rpy": FACING_X}}
    if gun:
        d["gun"] = gun
    return pattern_from_dict(d)


def _brute_objective(pattern, frame, w: PlacementWeights, th: Thresholds, vmap):
    """The objective from first principles: exact verdicts and the plan's ordering."""
    p = replace(pattern, frame=frame)
    verdicts = assess_holes(ROBOT, p, th, vmap)
    tips = np.array([v.peak_tip_deflection_m for v in verdicts if v.reachable])
    n_unreach = sum(not v.reachable for v in verdicts)
    if tips.size == 0:
        return n_unreach, math.inf
    kept = [v for v in verdicts if v.reachable and v.cls != "unsuitable"]
    order = order_holes([np.array([q for _, q in v.alternatives]) for v in kept], ROBOT.home,
                        ROBOT.limits, time_limit_s=plan_budget_s(len(kept)))
    waits = settle_estimate(ROBOT, order.q_visits, [kept[h].push_direction for h in order.order],
                            order.leg_times, p.gun, SETTLE_TOLERANCE_M)
    cycle = order.total_time + len(kept) * p.gun.duration_s + waits
    j = (w.mean_peak * tips.mean() / th.suitable_max_m
         + w.worst_peak * tips.max() / th.unsuitable_above_m
         + w.cycle * cycle / (len(p) * p.gun.duration_s))
    return n_unreach, float(j)


def test_placement_finds_the_brute_force_optimum():
    # a 9-hole panel; the region runs from too near (inside nothing) to beyond the reach, so
    # the reach rule bites: far candidates leave holes unreachable
    pattern = _panel()
    region = SearchRegion((0.5, -0.2, -0.3, -0.4), (1.05, 0.2, 0.3, 0.4), (6, 3, 4, 3))
    vmap = default_map()
    w, th = PlacementWeights(), Thresholds()
    advice = advise_placement(ROBOT, pattern, region, vmap, n_confirm=5)
    rows = region.grid()
    brute = [_brute_objective(pattern, frame_of(pattern, r), w, th, vmap) for r in rows]
    unreach = np.array([b[0] for b in brute])
    assert (unreach > 0).any() and (unreach == 0).any()  # the case exercises rule 1
    best = min(range(len(rows)), key=lambda i: brute[i])
    assert advice.best.n_unreachable == 0
    assert advice.best.index == best, (advice.best.to_dict(), rows[best], brute[best])
    assert advice.best.objective == pytest.approx(brute[best][1], rel=1e-9)
    # every screening row with an unreachable hole ranks after every row without
    flags = [c.n_unreachable > 0 for c in advice.ranked]
    assert flags == sorted(flags)
    assert np.array_equal(advice.unreachable_grid.ravel() > 0, unreach > 0)


def test_placement_beats_the_pattern_frame_on_the_flat_example():
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "flat_panel.json"
    pattern = pattern_from_dict(json.loads(path.read_text()))
    region = SearchRegion((0.55, -0.1, -0.2, -0.3), (0.85, 0.1, 0.2, 0.3), (4, 3, 3, 3))
    advice = advise_placement(ROBOT, pattern, region, default_map(), n_confirm=3)
    assert advice.current.n_unreachable > 0  # the example's corners are out of reach
    assert advice.best.rank_key() < advice.current.rank_key()
    assert sum(advice.best.holes_per_class.values()) == len(pattern)


def test_the_confirmed_cycle_estimate_brackets_the_planned_cycle():
    # blows + the ordering's time-optimal moves is a floor of the plan (no move beats them, no
    # dwell is shorter than its blows; <= 20 holes: Held-Karp, the plan's very order); the
    # waits of the carried ringing without the OCP's cancelling make a ceiling, up to the
    # moves' own vibration (5 %)
    pattern = _panel()
    region = SearchRegion((0.7, 0, 0, 0), (0.7, 0, 0, 0), (1, 1, 1, 1))
    est = advise_placement(ROBOT, pattern, region, default_map(), n_confirm=1).best
    res = plan(PlanRequest.for_robot(ROBOT, pattern), ROBOT, default_map())
    assert res.summary.n_planned == est.n_riveted == len(pattern)
    floor = est.blow_time_s + est.move_time_s
    assert floor * (1 - 1e-9) <= res.summary.cycle_time_s <= est.cycle_estimate_s * 1.05
    assert est.settle_time_s > 0 and est.cycle_estimate_s == pytest.approx(
        floor + est.settle_time_s)


def test_exact_screening_without_a_map_agrees_with_the_map_ranking_rule():
    pattern = _panel(n_side=2)
    region = SearchRegion((0.6, 0.0, 0.0, 0.0), (0.8, 0.0, 0.0, 0.0), (3, 1, 1, 1))
    advice = advise_placement(ROBOT, pattern, region, None, n_confirm=3)
    assert advice.screening == "exact"
    for c in advice.ranked:  # screening by the exact response: the same peaks as confirmed
        conf = next(k for k in advice.confirmed if k.index == c.index)
        assert c.worst_peak_m == pytest.approx(conf.worst_peak_m, rel=1e-12)


def test_region_errors_are_typed_and_name_the_axis():
    with pytest.raises(RegionError, match="x is inverted"):
        SearchRegion((1.0, 0, 0, 0), (0.5, 0, 0, 0), (2, 1, 1, 1))
    with pytest.raises(RegionError, match="y is empty"):
        SearchRegion((0.5, 0, 0, 0), (1.0, 1, 0, 0), (2, 0, 1, 1))
    with pytest.raises(RegionError, match="z is empty"):
        SearchRegion((0.5, 0, 0.2, 0), (1.0, 0, 0.2, 0), (2, 1, 3, 1))
    with pytest.raises(RegionError, match="x is huge"):
        SearchRegion((0.5, 0, 0, 0), (50.0, 0, 0, 0), (2, 1, 1, 1))
    with pytest.raises(RegionError, match="yaw is huge"):
        SearchRegion((0.5, 0, 0, -4.0), (1.0, 0, 0, 4.0), (2, 1, 1, 2))
    with pytest.raises(TooLargeError, match="limit is 10"):
        SearchRegion((0.5, 0, 0, 0), (1.0, 1, 0, 0), (4, 4, 1, 1)).check_size(10)
    r = SearchRegion.from_steps((0.5, 0, 0, 0), (1.0, 0, 0, 0), (0.1, 1, 1, 1))
    assert r.counts == (6, 1, 1, 1) and r.high[0] == pytest.approx(1.0)


# -- blow rate --------------------------------------------------------------------------------
@pytest.mark.parametrize("frame_x, pitch", [(0.7, 0.3), (0.85, 0.4)])
def test_blow_rate_minimum_matches_a_dense_brute_force_sweep(frame_x, pitch):
    pattern = _panel(n_side=2, pitch=pitch, frame=(frame_x, 0.0, 0.0))
    advice = advise_blow_rate(ROBOT, pattern, RateSweep(20.0, 40.0, 41), default_map())
    verdicts = assess_holes(ROBOT, pattern, vmap=default_map())
    q = np.array([v.q for v in verdicts])
    e = np.array([v.push_direction for v in verdicts])
    dense = np.linspace(20.0, 40.0, 2001)
    worst = np.array([impact_response(ROBOT, q, replace(pattern.gun, frequency_hz=f), e)
                      .peak_tip_deflection.max() for f in dense])
    k = int(np.argmin(worst))
    # the refined minimum is at least as low as the dense sweep's best, to its 0.01 Hz grid
    assert advice.best_worst_m <= worst[k] * (1 + 1e-3)
    assert advice.best_worst_m >= worst.min() * (1 - 1e-3)
    # the advised rate is a minimiser: the exact worst peak there is the minimum
    at_best = impact_response(ROBOT, q, replace(pattern.gun, frequency_hz=advice.best_hz), e)
    assert at_best.peak_tip_deflection.max() == pytest.approx(advice.best_worst_m, rel=1e-12)
    assert advice.best_worst_m <= advice.requested_worst_m
    # the requested rate's figure is the exact response at 30 Hz
    assert advice.requested_worst_m == pytest.approx(
        impact_response(ROBOT, q, pattern.gun, e).peak_tip_deflection.max(), rel=1e-12)
    assert advice.gain_m == pytest.approx(advice.requested_worst_m - advice.best_worst_m)


def test_blow_rate_range_errors():
    pattern = _panel(n_side=1)
    for sweep, text in ((RateSweep(40.0, 20.0), "inverted"), (RateSweep(30.0, 30.0), "empty"),
                        (RateSweep(20.0, 600.0), "below 500 Hz"),
                        (RateSweep(20.0, 40.0, 2), "n_rates")):
        with pytest.raises(InvalidParameterError, match=text):
            advise_blow_rate(ROBOT, pattern, sweep)


# -- resonance margin and the plan's warning ---------------------------------------------------
def test_resonance_margin_is_the_nearest_harmonic_to_the_nearest_mode():
    rng = np.random.default_rng(0)
    fn = np.sort(rng.uniform(8.0, 140.0, (200, 3)), axis=1)
    f = rng.uniform(15.0, 45.0, 200)
    m = resonance_margin(fn, f)
    k = np.arange(1, 200)
    brute = (np.abs(k[None, None, :] * f[:, None, None] - fn[..., None]) / fn[..., None])
    assert np.allclose(m.margin, brute.min(axis=(1, 2)), rtol=0, atol=1e-15)
    assert resonance_margin([[20.0, 61.0, 100.0]], 30.0).margin[0] == pytest.approx(1 / 61)


def _hole_frequencies(pattern):
    return np.array([v.natural_frequencies_hz for v in assess_holes(ROBOT, pattern)])


def test_a_pattern_on_a_resonance_gets_the_plan_warning():
    base = _panel(n_side=1)
    fn = _hole_frequencies(base)[0]
    on = replace(base, gun=Gun(frequency_hz=float(fn[0])))  # the blow rate on mode 1
    rates = np.linspace(20.0, 40.0, 201)  # a rate clear of every mode: check it is
    off_rate = float(rates[np.argmax(resonance_margin(fn, rates).margin)])
    assert resonance_margin(fn, off_rate).margin > 0.05
    off = replace(base, gun=Gun(frequency_hz=off_rate))
    opts = PlanOptions(timing="ruckig")
    res_on = plan(PlanRequest.for_robot(ROBOT, on, options=opts), ROBOT)
    res_off = plan(PlanRequest.for_robot(ROBOT, off, options=opts), ROBOT)
    assert len(res_on.summary.warnings) == 1
    assert "h0-0" in res_on.summary.warnings[0] and "below 5 %" in res_on.summary.warnings[0]
    assert res_off.summary.warnings == ()
    assert resonance_warnings(["a"], [fn], float(fn[1]) * 1.04)  # 4 % from mode 2: warned
    assert resonance_warnings(["a"], [fn], off_rate) == ()



# -- the suitable region of the front workspace -------------------------------------------------
def test_suitable_region_classes_match_an_exact_search_over_every_branch():
    from dynamics.kinematics import ik_all
    from planner.advice.workspace import suitable_region
    from planner.suitability import CLASSES

    region = suitable_region(ROBOT, default_map(), step_m=0.2)
    assert region.cls.shape == (6, 11, 11)
    th = Thresholds()
    rng = np.random.default_rng(1)
    idx = np.argwhere(region.cls < 3)
    for i, j, k in idx[rng.choice(len(idx), 25, replace=False)]:
        p = np.array([region.x[i], region.y[j], region.z[k]])
        sol = ik_all(ROBOT, p)
        ok = sol.reachable[0] & np.all((sol.q[0] >= ROBOT.joint_min) &
                                       (sol.q[0] <= ROBOT.joint_max), axis=1)
        tips = impact_response(ROBOT, sol.q[0][ok], Gun(), [1.0, 0.0, 0.0]).peak_tip_deflection
        # the map prunes branches only far (50 %) above the best: the best is always kept
        assert CLASSES[region.cls[i, j, k]] == th.classify(float(tips.min()))
        assert region.peak_tip_m[i, j, k] == pytest.approx(tips.min(), rel=1e-12)
    ext = region.extent()
    assert ext["n_suitable"] == int((region.cls == 0).sum()) > 0
    assert ext["n_reachable"] + ext["counts"]["unreachable"] == region.cls.size
