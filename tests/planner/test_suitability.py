import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dynamics.kinematics import BRANCHES, fk
from dynamics.response import impact_response
from dynamics.robot import paper_robot
from planner.errors import InvalidParameterError
from planner.pattern import pattern_from_dict
from planner.suitability import Thresholds, assess_holes

ROBOT = paper_robot()
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _pattern(points, normal=(1.0, 0.0, 0.0)):
    return pattern_from_dict(
        {
            "holes": [
                {"id": f"h{i}", "position": list(p), "normal": list(normal)}
                for i, p in enumerate(points)
            ]
        }
    )


def test_verdicts_equal_the_exact_response_on_every_branch():
    rng = np.random.default_rng(5)
    pts = np.c_[rng.uniform(0.4, 0.8, 12), rng.uniform(-0.4, 0.4, 12), rng.uniform(-0.4, 0.4, 12)]
    normal = np.array([0.8, 0.0, -0.6])
    verdicts = assess_holes(ROBOT, _pattern(pts, normal))
    for v in verdicts:
        assert v.reachable and v.branch in BRANCHES
        np.testing.assert_allclose(fk(ROBOT, v.q), v.position_base, atol=1e-9)
        exact = impact_response(ROBOT, v.q, direction=normal)
        np.testing.assert_allclose(
            v.peak_tip_deflection_m, exact.peak_tip_deflection[0], rtol=1e-12
        )
        np.testing.assert_allclose(v.peak_deflection_rad, exact.peak_deflection[0], rtol=1e-12)
        # the chosen branch is the least-vibration one among every usable branch
        for _, q_alt in v.alternatives:
            alt = impact_response(ROBOT, q_alt, direction=normal).peak_tip_deflection[0]
            assert alt >= v.peak_tip_deflection_m * (1 - 1e-12)
            assert alt <= v.peak_tip_deflection_m * 1.05


def test_unreachable_holes_carry_their_reason():
    pts = [[1.5, 0.0, 0.0], [0.0, 0.01, -0.5], [0.7, 0.0, 0.0]]
    v = assess_holes(ROBOT, _pattern(pts))
    assert [x.cls for x in v[:2]] == ["unreachable", "unreachable"]
    assert v[0].reason.startswith("beyond the reach: 1.5000 m")
    assert v[1].reason.startswith("inside the dead zone near the joint-1 axis: 0.0100 m")
    assert v[2].reachable
    # behind the robot: front needs q1 = 180 deg (beyond +-170), back reaches over the top
    assert assess_holes(ROBOT, _pattern([[-0.7, 0.0, 0.0]]))[0].branch.startswith("back")
    narrow = replace(
        ROBOT, joint_min=np.deg2rad([-170, -100, -180]), joint_max=np.deg2rad([170, 100, 180])
    )
    behind = assess_holes(narrow, _pattern([[-0.7, 0.0, 0.0]]))[0]
    assert behind.cls == "unreachable"
    assert behind.reason.startswith("every branch breaks a joint limit (front_up: q1 = 180.0 deg")
    assert "back_up: q2 = " in behind.reason


def test_classes_follow_the_thresholds():
    v = assess_holes(ROBOT, _pattern([[0.7, 0.0, 0.0]]))[0]
    tip = v.peak_tip_deflection_m
    assert (
        assess_holes(ROBOT, _pattern([[0.7, 0, 0]]), Thresholds(tip * 1.01, tip * 2))[0].cls
        == "suitable"
    )
    assert (
        assess_holes(ROBOT, _pattern([[0.7, 0, 0]]), Thresholds(tip * 0.5, tip * 1.01))[0].cls
        == "marginal"
    )
    bad = assess_holes(ROBOT, _pattern([[0.7, 0, 0]]), Thresholds(tip * 0.5, tip * 0.9))[0]
    assert bad.cls == "unsuitable" and "above the unsuitable limit" in bad.reason
    with pytest.raises(InvalidParameterError, match="suitable_max_m <= unsuitable_above_m"):
        Thresholds(2e-3, 1e-3)


def test_examples_hold_every_class():
    seen = set()
    for name in ("flat_panel.json", "curved_panel.json"):
        pat = pattern_from_dict(json.loads((EXAMPLES / name).read_text()))
        seen |= {v.cls for v in assess_holes(ROBOT, pat)}
    assert seen == {"suitable", "marginal", "unsuitable", "unreachable"}


def test_default_thresholds_are_the_shipped_maps_median_and_90th_percentile():
    from dynamics.vibration_map import default_map
    from planner.suitability import SUITABLE_MAX_M, UNSUITABLE_ABOVE_M

    stats = default_map().statistics()
    assert SUITABLE_MAX_M == pytest.approx(stats.value("peak_tip_deflection", 50), abs=5e-5)
    assert UNSUITABLE_ABOVE_M == pytest.approx(stats.value("peak_tip_deflection", 90), abs=5e-5)


def test_map_screening_keeps_the_exact_verdicts():
    from dynamics.vibration_map import default_map

    rng = np.random.default_rng(9)
    pts = np.c_[rng.uniform(0.3, 0.8, 30), rng.uniform(-0.5, 0.5, 30), rng.uniform(-0.5, 0.5, 30)]
    pattern = _pattern(pts, (0.6, 0.8, 0.0))  # horizontal push: the map applies
    plain = assess_holes(ROBOT, pattern)
    screened = assess_holes(ROBOT, pattern, vmap=default_map())
    for a, b in zip(plain, screened, strict=True):
        assert a.cls == b.cls and a.branch == b.branch
        assert a.peak_tip_deflection_m == b.peak_tip_deflection_m
