import casadi as ca
import numpy as np

from dynamics.rigid_body import casadi_dynamics, coriolis, gravity, inverse_dynamics, mass_matrix
from dynamics.robot import paper_robot
from tests.dynamics.peers import pin_dynamics

ROBOT = paper_robot()
RNG = np.random.default_rng(7)
N = 50
Q = RNG.uniform(-np.pi, np.pi, (N, 3))
QD = RNG.uniform(-3.5, 3.5, (N, 3))
QDD = RNG.uniform(-20, 20, (N, 3))


def test_newton_euler_matches_pinocchio():
    m, h, g, tau = (
        mass_matrix(ROBOT, Q),
        coriolis(ROBOT, Q, QD),
        gravity(ROBOT, Q),
        inverse_dynamics(ROBOT, Q, QD, QDD),
    )
    for i in range(N):
        pm, ph, pg, ptau, _ = pin_dynamics(ROBOT, Q[i], QD[i], QDD[i])
        np.testing.assert_allclose(m[i], pm, rtol=0, atol=1e-9)
        np.testing.assert_allclose(h[i], ph, rtol=0, atol=1e-9)
        np.testing.assert_allclose(g[i], pg, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tau[i], ptau, rtol=0, atol=1e-9)


def test_casadi_lagrangian_equals_numpy_newton_euler():
    cd = casadi_dynamics(ROBOT)
    f_m = cd.mass_matrix.map(N)
    f_h = cd.coriolis.map(N)
    f_g = cd.gravity.map(N)
    f_id = cd.inverse_dynamics.map(N)
    np.testing.assert_allclose(
        np.array(f_m(Q.T)).reshape(3, N, 3).transpose(1, 0, 2), mass_matrix(ROBOT, Q), atol=1e-12
    )
    np.testing.assert_allclose(np.array(f_h(Q.T, QD.T)).T, coriolis(ROBOT, Q, QD), atol=1e-10)
    np.testing.assert_allclose(np.array(f_g(Q.T)).T, gravity(ROBOT, Q), atol=1e-10)
    np.testing.assert_allclose(
        np.array(f_id(Q.T, QD.T, QDD.T)).T, inverse_dynamics(ROBOT, Q, QD, QDD), atol=1e-10
    )


def test_mass_matrix_symmetric_positive_definite():
    m = mass_matrix(ROBOT, RNG.uniform(-np.pi, np.pi, (1000, 3)))
    np.testing.assert_array_equal(m, np.swapaxes(m, -1, -2))
    assert (np.linalg.eigvalsh(m) > 0).all()


def test_mdot_minus_2c_is_skew_symmetric():
    """C from the Christoffel symbols of M (CasADi derivatives); H = C qd and Mdot - 2C skew."""
    q, qd = ca.SX.sym("q", 3), ca.SX.sym("qd", 3)
    m = casadi_dynamics(ROBOT).mass_matrix(q)
    dm = [ca.jacobian(m[:, j], q) for j in range(3)]  # dm[j][i, k] = dM_ij / dq_k
    c = ca.SX.zeros(3, 3)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                gamma = 0.5 * (dm[j][i, k] + dm[k][i, j] - dm[j][k, i])
                c[i, j] += gamma * qd[k]
    mdot = sum(ca.jacobian(m, q)[:, k].reshape((3, 3)) * qd[k] for k in range(3))
    f = ca.Function("f", [q, qd], [c, mdot])
    for i in range(N):
        cn, mdn = (np.array(x) for x in f(Q[i], QD[i]))
        np.testing.assert_allclose(cn @ QD[i], coriolis(ROBOT, Q[i], QD[i]), atol=1e-10)
        s = mdn - 2 * cn
        np.testing.assert_allclose(s, -s.T, atol=1e-10)


def test_newton_euler_keeps_the_stack_shape_pose_by_pose():
    q, qd, qdd = (a.reshape(5, 10, 3) for a in (Q, QD, QDD))
    tau = inverse_dynamics(ROBOT, q, qd, qdd)
    assert tau.shape == (5, 10, 3)
    for i in (0, 17, 49):
        one = inverse_dynamics(ROBOT, Q[i], QD[i], QDD[i])
        assert one.shape == (3,)
        np.testing.assert_allclose(tau.reshape(N, 3)[i], one, rtol=0, atol=1e-12)
    # rates broadcast against the poses; an empty stack stays empty
    np.testing.assert_allclose(inverse_dynamics(ROBOT, Q, np.zeros(3), np.zeros(3)),
                               gravity(ROBOT, Q), rtol=0, atol=1e-12)
    assert inverse_dynamics(ROBOT, Q[:0], QD[:0], QDD[:0]).shape == (0, 3)
    assert mass_matrix(ROBOT, q).shape == (5, 10, 3, 3)


def test_a_large_stack_in_blocks_gives_the_bits_of_one_pass(monkeypatch):
    """Blocks of BLOCK_POSES (a cache's worth) change no bit: each pose is computed alone."""
    import dynamics.rigid_body as rb

    rng = np.random.default_rng(5)
    n = 2 * 64 + 37
    q, qd, qdd = (rng.uniform(-2.0, 2.0, (n, 3)) for _ in range(3))
    whole = inverse_dynamics(ROBOT, q, qd, qdd)  # one pass: n <= BLOCK_POSES
    monkeypatch.setattr(rb, "BLOCK_POSES", 64)
    blocked = inverse_dynamics(ROBOT, q.reshape(n, 1, 3), qd.reshape(n, 1, 3),
                               qdd.reshape(n, 1, 3))
    assert blocked.shape == (n, 1, 3)
    np.testing.assert_array_equal(blocked.reshape(n, 3), whole)
    np.testing.assert_array_equal(gravity(ROBOT, q), rb._rnea(ROBOT, q, 0 * q, 0 * q, True))
    monkeypatch.setattr(rb, "BLOCK_POSES", 8192)
    np.testing.assert_array_equal(gravity(ROBOT, q), rb._rnea(ROBOT, q, 0 * q, 0 * q, True))
