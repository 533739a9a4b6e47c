import numpy as np
import pytest

from dynamics.errors import InvalidParameterError
from dynamics.robot import Limits, RobotModel, default_limits, paper_robot


def _kwargs(**over):
    r = paper_robot()
    kw = dict(
        name="x",
        masses=r.masses,
        lengths=r.lengths,
        com=r.com,
        inertia=r.inertia,
        stiffness=r.stiffness,
        limits=r.limits,
    )
    kw.update(over)
    return kw


def test_table_1_and_default_limits():
    r = paper_robot()
    np.testing.assert_array_equal(r.masses, [10, 20, 20])
    np.testing.assert_array_equal(r.lengths, [0, 0.5, 0.5])
    np.testing.assert_array_equal(r.stiffness, [78_500] * 3)
    np.testing.assert_array_equal(r.inertia[1], np.diag([0.01, 0.02, 0.02]))
    np.testing.assert_allclose(np.rad2deg(r.limits.velocity), [195, 175, 180])
    np.testing.assert_array_equal(r.limits.acceleration, [20, 20, 20])
    np.testing.assert_array_equal(r.limits.jerk, [400, 400, 400])
    np.testing.assert_array_equal(r.limits.torque, [150, 300, 90])
    with pytest.raises(ValueError):
        r.masses[0] = 1.0  # frozen arrays


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("masses", [10.0, -1.0, 20.0], r"masses\[1\] must be > 0, got -1\.0"),
        ("masses", [10.0, 0.0, 20.0], r"masses\[1\] must be > 0, got 0\.0"),
        ("stiffness", [78500.0, 78500.0, 0.0], r"stiffness\[2\] must be > 0, got 0\.0"),
        ("masses", [10.0, np.nan, 20.0], r"masses must be finite"),
    ],
)
def test_invalid_model_values_name_the_value(field, value, match):
    with pytest.raises(InvalidParameterError, match=match):
        RobotModel(**_kwargs(**{field: value}))


def test_inertia_not_symmetric_or_not_psd():
    bad = np.array(paper_robot().inertia)
    bad[2, 0, 1] = 0.005
    with pytest.raises(InvalidParameterError, match=r"inertia\[2\] must be symmetric"):
        RobotModel(**_kwargs(inertia=bad))
    neg = np.array(paper_robot().inertia)
    neg[1] = np.diag([0.01, -0.02, 0.02])
    with pytest.raises(InvalidParameterError, match=r"inertia\[1\] must be positive semi-definite"):
        RobotModel(**_kwargs(inertia=neg))


@pytest.mark.parametrize("name", ["velocity", "acceleration", "jerk", "torque"])
@pytest.mark.parametrize("value", [0.0, -3.0])
def test_limits_must_be_positive(name, value):
    kw = default_limits().to_dict()
    kw[name] = [1.0, value, 1.0]
    with pytest.raises(InvalidParameterError, match=rf"limits\.{name}\[1\] must be > 0"):
        Limits(**kw)
