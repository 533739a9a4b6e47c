import numpy as np

from dynamics.modal import generalized_modes, modal_analysis
from dynamics.rigid_body import mass_matrix
from dynamics.robot import paper_robot
from tests.dynamics.peers import pin_dynamics

ROBOT = paper_robot()
RNG = np.random.default_rng(11)


def test_diagonal_system_frequencies_are_sqrt_k_over_m():
    m = np.diag([4.0, 1.0, 9.0])
    k = np.array([16.0, 25.0, 9.0])
    modes = generalized_modes(m, k)
    np.testing.assert_allclose(modes.omega, np.sort(np.sqrt(k / np.diag(m))))  # 1, 2, 5
    np.testing.assert_allclose(
        np.abs(modes.shapes), [[0, 0.5, 0], [0, 0, 1], [1 / 3, 0, 0]], atol=1e-15
    )


def test_hand_solved_arm_frequencies_from_pinocchio_mass_matrix():
    """Joint 1 decouples (M12 = M13 = 0 for this arm): w1^2 = k / M11; the 2x2 block solves
    det(K - w^2 M) = 0 by the quadratic formula."""
    k = 78_500.0
    for q in RNG.uniform(-np.pi, np.pi, (10, 3)):
        pm, *_ = pin_dynamics(ROBOT, q, np.zeros(3), np.zeros(3))
        assert abs(pm[0, 1]) < 1e-12 and abs(pm[0, 2]) < 1e-12
        w_joint1 = np.sqrt(k / pm[0, 0])
        a, b, c = pm[1, 1], pm[1, 2], pm[2, 2]
        # (k - x a)(k - x c) - x^2 b^2 = 0, x = w^2
        qa, qb, qc = a * c - b * b, -k * (a + c), k * k
        disc = np.sqrt(qb * qb - 4 * qa * qc)
        x = np.array([(-qb - disc) / (2 * qa), (-qb + disc) / (2 * qa)])
        expected = np.sort(np.r_[w_joint1, np.sqrt(x)])
        np.testing.assert_allclose(modal_analysis(ROBOT, q).omega, expected, rtol=1e-12)


def test_modes_mass_normalised_ascending_and_signed():
    q = RNG.uniform(-np.pi, np.pi, (500, 3))
    modes = modal_analysis(ROBOT, q)
    m = mass_matrix(ROBOT, q)
    phi = modes.shapes
    np.testing.assert_allclose(
        np.swapaxes(phi, 1, 2) @ m @ phi, np.broadcast_to(np.eye(3), m.shape), atol=1e-12
    )
    k = np.diag(ROBOT.stiffness)
    np.testing.assert_allclose(
        k @ phi, m @ phi * modes.omega[:, None, :] ** 2, rtol=1e-9, atol=1e-6
    )
    assert (np.diff(modes.omega, axis=1) >= 0).all()
    idx = np.argmax(np.abs(phi), axis=1)
    assert (np.take_along_axis(phi, idx[:, None, :], axis=1) > 0).all()
    f = modes.frequencies_hz
    assert f.min() > 10 and f.max() < 250
