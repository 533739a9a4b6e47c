"""Rigid-link dynamics M(q) qdd + H(q, qd) + G(q) = tau (the paper's Eq. 1, 9, 10).

Two independent derivations from the same kinematic description (`dynamics.kinematics.chain`):
- numpy, batched: the recursive Newton-Euler algorithm in the base frame (over the chain's
  component-major walk, `chain_rows`);
- CasADi, symbolic: the Lagrangian, differentiated automatically (for the OCP).
Tests hold both to Pinocchio.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from dynamics.compiled_code import load_function
from dynamics.kinematics import _as_poses, chain_rows
from dynamics.robot import RobotModel, model_key

# poses per Newton-Euler pass: a larger stack's temporaries leave the cache, and past glibc's
# mmap threshold (32 MiB) each is fresh memory faulted in page by page (150,000 poses: 0.82 s
# in one pass on fresh memory, 0.07 s in blocks of 8192; the same bits, tests)
BLOCK_POSES = 8192


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for component-major stacks, shape (3, n): one contiguous row per component."""
    out = np.empty_like(a)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def _centripetal(w: np.ndarray, v: np.ndarray, ww: np.ndarray) -> np.ndarray:
    """w x (w x v) = w (w . v) - v |w|^2, shape (3, n), for component-major stacks; ww (n,)
    is |w|^2 (a link's two terms share it)."""
    return w * np.einsum("an,an->n", w, v) - v * ww


def _inertia_times(rot: np.ndarray, inertia: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A link's world-frame inertia times v, R (I (R^T v)), shape (3, n): rot (3, 3, n) the
    link's frame, inertia (3, 3) [kg m^2] in it, v (3, n)."""
    local = inertia @ np.einsum("abn,an->bn", rot, v)  # link frame
    return np.einsum("abn,bn->an", rot, local)


def _rnea(robot: RobotModel, q, qd, qdd, with_gravity: bool) -> np.ndarray:
    """Newton-Euler inverse dynamics, world frame, shape (..., 3), [N m].

    The stack is walked component-major, (3, n): every vector operation runs over one
    contiguous row of n rather than n tiny (3,) vectors. Link inertias act in each
    link's frame: I_world v = R (I (R^T v)), three small products instead of forming R I R^T.
    A large stack goes in blocks of BLOCK_POSES (`_rnea_rows`).
    """
    q = _as_poses(q)
    lead = q.shape[:-1]
    n = int(np.prod(lead, dtype=np.int64))
    q = q.reshape(n, 3)
    qd = np.broadcast_to(_as_poses(qd, "qd"), lead + (3,)).reshape(n, 3).T
    qdd = np.broadcast_to(_as_poses(qdd, "qdd"), lead + (3,)).reshape(n, 3).T
    tau = np.empty((3, n))
    for lo in range(0, n, BLOCK_POSES):
        hi = min(lo + BLOCK_POSES, n)
        tau[:, lo:hi] = _rnea_rows(robot, q[lo:hi], qd[:, lo:hi], qdd[:, lo:hi], with_gravity)
    return tau.T.reshape(lead + (3,))


def _rnea_rows(robot: RobotModel, q, qd, qdd, with_gravity: bool) -> np.ndarray:
    """`_rnea` on one block: q (n, 3), qd and qdd (3, n) -> tau (3, n), [N m]."""
    n = q.shape[0]
    st = chain_rows(robot, q)
    rot, origin, axis, com, tool = st.rotation, st.origin, st.axis, st.com, st.tool
    acc = np.zeros((3, n))
    acc[2] = robot.gravity if with_gravity else 0.0  # base accelerates up: gravity
    prev = np.zeros((3, n))
    w = wd = ww = None  # the base is at rest
    forces, moments = [], []
    for i in range(3):
        z, o, r_i = axis[i], origin[i], rot[i]
        d = o - prev
        if w is None:  # its parent at rest: no rotation terms
            wd, w = z * qdd[i], z * qd[i]
        else:
            acc = acc + _cross_rows(wd, d) + _centripetal(w, d, ww)
            wd = wd + z * qdd[i] + _cross_rows(w, z * qd[i])
            w = w + z * qd[i]
        ww = np.einsum("an,an->n", w, w)  # this link's, and its child's parent term
        r = com[i] - o
        acc_c = acc + _cross_rows(wd, r) + _centripetal(w, r, ww)
        forces.append(robot.masses[i] * acc_c)
        inertia = robot.inertia[i]
        moments.append(_inertia_times(r_i, inertia, wd)
                       + _cross_rows(w, _inertia_times(r_i, inertia, w)))
        prev = o
    tau = np.empty((3, n))
    f_next = n_next = None  # nothing beyond the last link
    o_next = tool
    for i in reversed(range(3)):
        o = origin[i]
        moment = moments[i] + _cross_rows(com[i] - o, forces[i])
        if f_next is not None:
            moment = moment + n_next + _cross_rows(o_next - o, f_next)
            f_next = forces[i] + f_next
        else:
            f_next = forces[i]
        n_next, o_next = moment, o
        tau[i] = np.einsum("an,an->n", axis[i], moment)
    return tau


def inverse_dynamics(robot: RobotModel, q, qd, qdd) -> np.ndarray:
    """tau = M qdd + H + G, shape (..., 3), [N m]; q [rad], qd [rad/s], qdd [rad/s^2]."""
    return _rnea(robot, q, qd, qdd, with_gravity=True)


def gravity(robot: RobotModel, q) -> np.ndarray:
    """G(q), shape (..., 3), [N m]."""
    q = _as_poses(q)
    zero = np.zeros_like(q)
    return _rnea(robot, q, zero, zero, with_gravity=True)


def coriolis(robot: RobotModel, q, qd) -> np.ndarray:
    """H(q, qd) = C(q, qd) qd, Coriolis and centrifugal, shape (..., 3), [N m]."""
    q = _as_poses(q)
    return _rnea(robot, q, qd, np.zeros_like(q), with_gravity=False)


def mass_matrix(robot: RobotModel, q) -> np.ndarray:
    """M(q), shape (..., 3, 3), [kg m^2]: column j is Newton-Euler with qdd = e_j, no gravity."""
    q = _as_poses(q)
    lead = q.shape[:-1]
    q3 = np.broadcast_to(q[..., None, :], lead + (3, 3))  # one Newton-Euler pass, 3 columns
    unit = np.broadcast_to(np.eye(3), lead + (3, 3))
    m = np.swapaxes(_rnea(robot, q3, np.zeros_like(q3), unit, False), -1, -2)
    return 0.5 * (m + np.swapaxes(m, -1, -2))  # exact up to rounding; make it exactly symmetric


# -- CasADi: the Lagrangian ------------------------------------------------------------------


def _ca_rotation(axis: np.ndarray, angle) -> ca.SX:
    k = ca.DM([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return ca.DM.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * (k @ k)


@dataclass(frozen=True)
class CasadiDynamics:
    """CasADi Functions of one pose (column vectors of 3); call them on DM, SX or MX.

    fk(q) -> p; jacobian(q) -> J; mass_matrix(q) -> M; coriolis(q, qd) -> H; gravity(q) -> G;
    inverse_dynamics(q, qd, qdd) -> tau. Units as the numpy versions.
    """

    fk: ca.Function
    jacobian: ca.Function
    mass_matrix: ca.Function
    coriolis: ca.Function
    gravity: ca.Function
    inverse_dynamics: ca.Function


def casadi_dynamics(robot: RobotModel) -> CasadiDynamics:
    """Derive M, H, G from the kinetic and potential energy with automatic differentiation."""
    return _casadi_cached(_RobotKey(robot))


class _RobotKey:
    """Hashable wrapper so the symbolic derivation runs once per distinct robot
    (`dynamics.robot.model_key`)."""

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self._key = model_key(robot)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _RobotKey) and self._key == other._key


@lru_cache(maxsize=8)
def _casadi_cached(key: _RobotKey) -> CasadiDynamics:
    robot = key.robot
    q, qd, qdd = ca.SX.sym("q", 3), ca.SX.sym("qd", 3), ca.SX.sym("qdd", 3)
    rot = ca.SX.eye(3)
    pos = ca.SX.zeros(3)
    omega = ca.SX.zeros(3)
    kinetic, potential = 0, 0
    for i in range(3):
        pos = pos + rot @ robot.joint_offsets[i]
        omega = omega + (rot @ robot.joint_axes[i]) * qd[i]
        rot = rot @ _ca_rotation(robot.joint_axes[i], q[i])
        com = pos + rot @ robot.com[i]
        v_com = ca.jtimes(com, q, qd)
        w_body = rot.T @ omega
        kinetic += 0.5 * robot.masses[i] * ca.dot(v_com, v_com)
        kinetic += 0.5 * ca.dot(w_body, ca.DM(robot.inertia[i]) @ w_body)
        potential += robot.masses[i] * robot.gravity * com[2]
    tool = pos + rot @ robot.tool_offset
    m = ca.hessian(kinetic, qd)[0]
    h = ca.jtimes(m @ qd, q, qd) - ca.gradient(kinetic, q)
    g = ca.gradient(potential, q)
    m, h, g = ca.simplify(m), ca.simplify(h), ca.simplify(g)
    return CasadiDynamics(
        fk=ca.Function("fk", [q], [tool]),
        jacobian=ca.Function("jacobian", [q], [ca.jacobian(tool, q)]),
        mass_matrix=ca.Function("mass_matrix", [q], [m]),
        coriolis=ca.Function("coriolis", [q, qd], [h]),
        gravity=ca.Function("gravity", [q], [g]),
        inverse_dynamics=ca.Function("inverse_dynamics", [q, qd, qdd], [m @ qdd + h + g]),
    )


def mass_and_jacobian(robot: RobotModel, q) -> tuple[np.ndarray, np.ndarray]:
    """M(q) [kg m^2] and the tool point's J(q) [m/rad], each (n, 3, 3), for poses q (n, 3)
    [rad], from the CasADi twin mapped over the stack (equal to the numpy ones to rounding,
    ~15x faster for the small stacks of one move; both from one function, one call; compiled
    where `rivetplan solvers compile` ran: `compiled_functions`)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    mass, jac = _mapped(_RobotKey(robot), "mass_jacobian", n)(q.T)
    mass = mass.full().reshape(3, n, 3).transpose(1, 0, 2)
    jac = jac.full().reshape(3, n, 3).transpose(1, 0, 2)
    return 0.5 * (mass + np.swapaxes(mass, 1, 2)), jac


def mapped_torque_gravity(robot: RobotModel, n: int) -> ca.Function:
    """(tau(q, qd, qdd), G(q)) of the CasADi twin mapped over n column states, [N m], each
    (3, n) for q, qd, qdd (3, n) [rad, rad/s, rad/s^2] (cached; compiled where `rivetplan
    solvers compile` ran): one call, G shared (a move's torque prediction needs both: half
    the time of the inverse dynamics over twice the columns)."""
    return _mapped(_RobotKey(robot), "torque_gravity", n)


def compiled_functions(robot: RobotModel) -> list[ca.Function]:
    """The interpreted CasADi functions of one pose or state that `rivetplan solvers compile`
    compiles for this robot (mapped over stacks, they run once or more per move): M and J,
    (tau, G). The planner loads their libraries, when there, through `mass_and_jacobian` and
    `mapped_torque_gravity` (`dynamics.compiled_code`)."""
    return [_one_pose(_RobotKey(robot), name) for name in _FUNCTIONS]


def reload_compiled() -> None:
    """Forget the loaded functions, so that libraries compiled since are loaded."""
    _loaded.cache_clear()
    _mapped.cache_clear()


_FUNCTIONS = ("mass_jacobian", "torque_gravity")


def _one_pose(key: _RobotKey, name: str) -> ca.Function:
    dyn = _casadi_cached(key)
    q, qd, qdd = (ca.SX.sym(s, 3) for s in ("q", "qd", "qdd"))
    if name == "mass_jacobian":
        return ca.Function(name, [q], [dyn.mass_matrix(q), dyn.jacobian(q)])
    g = dyn.gravity(q)
    return ca.Function(name, [q, qd, qdd], [dyn.mass_matrix(q) @ qdd + dyn.coriolis(q, qd) + g,
                                            g])


@lru_cache(maxsize=16)
def _loaded(key: _RobotKey, name: str) -> ca.Function:
    return load_function(_one_pose(key, name))


@lru_cache(maxsize=128)
def _mapped(key: _RobotKey, name: str, n: int) -> ca.Function:
    return _loaded(key, name).map(n)
