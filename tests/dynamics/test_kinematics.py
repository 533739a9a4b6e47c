import numpy as np
import pytest

from dynamics.errors import UnreachableError
from dynamics.kinematics import BRANCHES, fk, ik, ik_all, jacobian, jacobian_dot
from dynamics.robot import paper_robot
from tests.dynamics.peers import pin_dynamics

ROBOT = paper_robot()
RNG = np.random.default_rng(20261213)


def test_fk_is_equation_4():
    q = RNG.uniform(-np.pi, np.pi, (500, 3))
    c1, s1 = np.cos(q[:, 0]), np.sin(q[:, 0])
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    c23, s23 = np.cos(q[:, 1] + q[:, 2]), np.sin(q[:, 1] + q[:, 2])
    a2 = a3 = 0.5
    expected = np.stack(
        [a2 * c1 * c2 + a3 * c1 * c23, a2 * s1 * c2 + a3 * s1 * c23, -a2 * s2 - a3 * s23], -1
    )
    np.testing.assert_allclose(fk(ROBOT, q), expected, atol=1e-15)
    np.testing.assert_allclose(fk(ROBOT, q[0]), expected[0], atol=1e-15)  # one pose, shape (3,)


def test_fk_matches_pinocchio():
    for q in RNG.uniform(-np.pi, np.pi, (20, 3)):
        *_, tool = pin_dynamics(ROBOT, q, np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(fk(ROBOT, q), tool, atol=1e-14)


def test_fk_of_ik_on_every_branch_and_input_among_branches():
    q = RNG.uniform(-np.pi, np.pi, (2000, 3))
    q[:, 0] = RNG.uniform(np.deg2rad(-170), np.deg2rad(170), 2000)
    p = fk(ROBOT, q)
    keep = np.hypot(p[:, 0], p[:, 1]) > 1e-3  # off the joint-1 axis
    q, p = q[keep], p[keep]
    assert len(p) >= 1000
    sol = ik(ROBOT, p)
    assert sol.reachable.all()
    for b in range(4):
        np.testing.assert_allclose(fk(ROBOT, sol.q[:, b]), p, atol=1e-9)
    wrapped = (q + np.pi) % (2 * np.pi) - np.pi
    diff = np.abs(((sol.q - wrapped[:, None, :]) + np.pi) % (2 * np.pi) - np.pi).max(axis=2)
    assert (diff.min(axis=1) < 1e-6).all()


def test_branch_labels_follow_the_geometry():
    sol = ik(ROBOT, np.array([0.7, 0.0, 0.0]))
    assert sol.branches == BRANCHES
    q = dict(zip(BRANCHES, sol.q[0], strict=True))
    elbow_z = {k: -0.5 * np.sin(v[1]) for k, v in q.items()}  # z of the elbow
    assert elbow_z["front_up"] > 0 > elbow_z["front_down"]
    assert elbow_z["back_up"] > 0 > elbow_z["back_down"]
    assert abs(q["front_up"][0]) < 1e-12 and abs(abs(q["back_up"][0]) - np.pi) < 1e-12


def test_point_on_joint_1_axis_takes_the_reference_angle():
    sol = ik(ROBOT, np.array([0.0, 0.0, -0.6]), q1_ref=0.3)
    assert sol.on_axis.all()
    np.testing.assert_allclose(sol.q[0, 0, 0], 0.3)
    for b in range(4):
        np.testing.assert_allclose(fk(ROBOT, sol.q[0, b]), [0, 0, -0.6], atol=1e-12)


def test_out_of_reach_names_point_and_reach():
    with pytest.raises(
        UnreachableError,
        match=r"point \[1\.2, 0\.0, 0\.0\] m is out of reach.*"
        r"\[0, 1\] m",
    ) as err:
        ik(ROBOT, np.array([[0.5, 0, 0], [1.2, 0, 0]]))
    assert err.value.details[0]["index"] == 1
    sol = ik_all(ROBOT, np.array([[1.2, 0, 0]]))
    assert not sol.reachable.any()


def test_jacobian_and_its_derivative_against_finite_differences():
    q = RNG.uniform(-np.pi, np.pi, (200, 3))
    qd = RNG.uniform(-3, 3, (200, 3))
    h = 1e-6
    jac = jacobian(ROBOT, q)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        fd = (fk(ROBOT, q + e) - fk(ROBOT, q - e)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, j], fd, atol=1e-9)
    fd_dot = (jacobian(ROBOT, q + h * qd) - jacobian(ROBOT, q - h * qd)) / (2 * h)
    np.testing.assert_allclose(jacobian_dot(ROBOT, q, qd), fd_dot, atol=1e-8)


def test_component_major_chain_is_the_chain():
    from dynamics.kinematics import chain, chain_rows

    robot = paper_robot()
    q = np.random.default_rng(3).uniform(-np.pi, np.pi, (4, 5, 3))
    st, rows = chain(robot, q), chain_rows(robot, q)
    for name in ("rotation", "origin", "axis", "com", "tool"):
        lead_first = np.moveaxis(getattr(rows, name), -1, 0).reshape(getattr(st, name).shape)
        np.testing.assert_allclose(lead_first, getattr(st, name), rtol=0, atol=1e-15)
    one = chain_rows(robot, q[1, 2])
    np.testing.assert_allclose(one.tool[:, 0], fk(robot, q[1, 2]), rtol=0, atol=1e-15)
