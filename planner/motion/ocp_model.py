"""The CasADi NLP behind the OCP backend: built once per robot, grid size and constraint set,
solved per move with new parameters and bounds.

Per move, L = max_j |target_j - current_j| [rad] and T_ref = ruckig's time [s] scale the
problem: t~ = t / T_ref, q~ = (q - current) / L, a~ = qdd T_ref^2 / L. The move has N equal
intervals of length h~ = T~ / N (T~ free) with constant jerk, i.e. piecewise-linear
acceleration: the unknowns are the knot accelerations a~_1 .. a~_{N-1} (a~_0 = a~_N = 0: at
rest at both ends), and everything else follows in closed form from the hat functions:

    jerk on interval k  = (a~_{k+1} - a~_k) / h~                     (in units L / T_ref^3)
    qd~ at knot k       = h~ (sum_{m<k} a~_m + a~_k / 2)
    q~ at knot k        = h~^2 (sum_{m<k} (k - m) a~_m + a~_k / 6)
    arrival             : sum_m a~_m = 0 (at rest), h~^2 sum_m (N - m) a~_m = d~ (on target).

Decision vector w = [T~, a~ ((N-1) x 3, row-major), Z (Re z_i, Im z_i of the three modes at
arrival, over z_ref), s (the residual bound's slack), tau~ (the wait after arrival before the
first blow, over T_ref)] and, in the exact-torque variant, the
lifted knot states x = (q~_k, qd~_k), k = 1 .. N-1 ((N-1) x 6), which keep the torque rows
sparse. Constraints g, in this order (`OcpLayout`):

1. jerk: (a~_{k+1} - a~_k) / (kappa h~) in [-1, 1], kappa = j_max T_ref^3 / L, one
   two-sided row per interval and joint (3 N). The two linear rows
   -kappa h~ <= a~_{k+1} - a~_k <= kappa h~ (6 N) were chosen when moves started at rest
   (the quotient then made IPOPT crawl on a few torque-limited moves); from a ringing the
   quotient's smaller KKT system took IPOPT's CPU time on the flat example's 239 legs from
   5.88 to 4.78 s and on the 100-hole grid's from 2.6 to 2.1 s, the fire times within
   0.1 %. IPOPT's retry (`two_row_jerk`, with the exact torque Hessian) keeps the two rows:
   of bench/limits.py's first 1,000 stress moves 21 fall back to ruckig (30 with the quotient
   in the retry too, 23 with the two rows throughout);
2. arrival at rest on the target (6);
3. modal state at arrival: Z - z(a~, T~) / z_ref = 0 (6), z below;
4. residual tip amplitude at the first blow, sum_i c_i e^{-sigma_i tau} sqrt(|z_i|^2 / w_di^2
   + eps_i^2) / tol - s <= fraction (1) (a mode the move cannot cancel, e.g. the top mode
   against the jerk limit, is waited out: the OCP minimises the time to fire, T + tau):
   |z_i| / w_di is the amplitude of mode i, c_i = |J phi_i|; eps_i smooths
   the root; s >= 0 is a slack priced in the objective (an exact penalty: s = 0 whenever the
   bound can be met at a price below w_slack), so the NLP is always feasible;
5. (exact torque) the lifted knot states: qd~_k = qd~_{k-1} + h~ (a~_{k-1} + a~_k) / 2 and
   q~_k = q~_{k-1} + h~ qd~_{k-1} + h~^2 (a~_{k-1} / 3 + a~_k / 6) (6 (N-1)), with the joint
   range as bounds on q~_k;
6. (optional) velocity at the knots and inside every interval: qd~_k and qd~_k + a~_k h~ / 2
   in [-v~, v~] (6 (N-1); lifted: qd~_k is a bounded variable, 3 (N-1) rows); this holds
   |qd| <= v everywhere: inside an interval qd peaks only where qdd crosses zero, and then by
   at most qdd_k h / 2 above qd_k;
7. (optional) torque / tau_max at the knots 1 .. N-1 and the interval midpoints
   (3 (2N - 1), `torque_points`), either
   - linearised: M_j qdd_j + b_j with M_j = M(q_j), b_j = H(q_j, qd_j) + G(q_j) of a previous
     iterate, parameters (the rows are linear in a~; the backend re-linearises), or
   - exact: the CasADi Lagrangian (`dynamics.rigid_body.casadi_dynamics`) of the lifted
     states. Joint 1 turns about the gravity axis, so the rigid-body torque does not depend on
     q1 and is evaluated at q1 = 0 (checked numerically at build time; where it does not
     hold, the full pose is used). IPOPT gets the Hessian of the Lagrangian without the
     torque rows' curvature (their Jacobian is exact) unless asked for the exact one: the
     torque Hessian was three quarters of the solve time and the iterations hardly change.
Acceleration limits are bounds on a~ (exact: acceleration is piecewise linear).
Objective: T~ + tau~ + (w_vib / T_ref) E / E_tol + w_jerk int (j / j_max)^2 dt~ + (w_slack /
T_ref) s, E the modal energy at the first blow.

Residual vibration (MODEL.md): eta_i'' + 2 zeta w_i eta_i' + w_i^2 eta_i = f_i(t) with
f = -Phi^T M qdd(t), the modes those of the pose the arm is at: interval k has the modes of a
reference path at its mid-time (`ocp_modes`: omega_k, P_k = Phi_k^T M_k, and R_k mapping its
modal coordinates into the next interval's, the target's after the last). With lambda =
-sigma + i w_d the complex state z' = lambda z + f (eta = Im z / w_d, eta' = Im(lambda z) / w_d)
propagates exactly over an interval with piecewise-linear forcing: z_{k+1} = E z_k + alpha f_k
+ beta f_{k+1}, E = e^{lambda h}, alpha = h (phi1 - phi2), beta = h phi2, phi1(x) = (e^x - 1) /
x, phi2(x) = (e^x - 1 - x) / x^2 at x = lambda h (series for small |x|), then crosses into the
next interval's modes through (eta, eta'). It starts from the departure state z_init (the
ringing the move starts in); d (z_offset) corrects what is left between this model and the
exact propagation of the emitted move (`ocp_problem`).

Robust (n_models > 1): the same recursion runs in each further model of a band (its own
per-interval modes, target modes, damping, departure state and correction: `model_params`),
each with its own Z block and residual row, so the bound holds in every model at the one
wait tau; the energy term stays the nominal model's.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from dynamics.rigid_body import casadi_dynamics
from dynamics.robot import RobotModel
from planner.motion import compiled as compiled_nlp

logger = logging.getLogger(__name__)

# IPOPT's own MUMPS defaults (scaling, permutation, ordering, one refinement step), which
# `build`'s options leave out for speed: a retry after a failed solve and the robust NLPs
# (their residual rows nearly parallel) keep them (`OcpBackend.retry_ipopt`, `robust_ipopt`)
MUMPS_CAREFUL = (("ipopt.mumps_scaling", 77), ("ipopt.mumps_permuting_scaling", 7),
                 ("ipopt.mumps_pivot_order", 7), ("ipopt.min_refinement_steps", 1))
SERIES_BELOW = 1e-2  # |lambda h| below which phi1, phi2 use their Taylor series
PIECE_PARAMS = 21  # per interval: omega (3), P row-major (9), R row-major (9) (`ocp_modes`)

# parameter vector layout (name, size)
PARAMS = (
    ("q0", 3),  # current pose [rad]
    ("scale", 1),  # L [rad]
    ("t_ref", 1),  # T_ref [s]
    ("delta", 3),  # (target - current) / L
    ("kappa", 3),  # j_max T_ref^3 / L per joint
    ("tau_max", 3),  # torque limits [N m] (already with the margin)
    ("omega", 3),  # modal frequencies at the target [rad/s]
    ("participation", 9),  # Phi^T M at the target, row-major
    ("mode_tip", 3),  # |J phi_i| [m]
    ("zeta", 1),
    ("tol", 1),  # residual tolerance [m]
    ("eps", 3),  # smoothing of each amplitude in the bound [modal amplitude]
    ("e_tol", 1),  # energy normalisation [J]
    ("z_ref", 1),  # modal-state scale
    ("w_vib", 1),  # vibration weight / T_ref
    ("w_jerk", 1),  # jerk weight (relative to the move time)
    ("w_slack", 1),  # price of the residual bound's slack / T_ref
    ("z_init", 6),  # departure modal state (Re, Im of z_i) in interval 0's modes / z_ref
    ("z_offset", 6),  # model correction of the arrival state (Re, Im) / z_ref
)


def param_slices() -> dict[str, slice]:
    out, at = {}, 0
    for name, size in PARAMS:
        out[name] = slice(at, at + size)
        at += size
    return out


N_PARAMS = sum(size for _, size in PARAMS)


@dataclass(frozen=True)
class OcpLayout:
    """Where things sit in w and g (see the module docstring); empty slices when left out."""

    n: int
    n_w: int
    n_g: int
    a: slice
    z: slice
    slack: slice
    wait: slice
    x: slice
    g_jerk: slice
    g_end: slice
    g_modal: slice
    g_res: slice
    g_lift: slice
    g_vel: slice
    g_tau: slice
    two_row_jerk: bool = False  # g_jerk as two linear rows per interval and joint (6 N)

    @property
    def lifted(self) -> bool:
        return self.x.stop > self.x.start

    @property
    def models(self) -> int:
        """How many models the residual bound holds in (the nominal one, then a band's)."""
        return (self.z.stop - self.z.start) // 6


def _slices(sizes) -> list[slice]:
    ends = np.cumsum(sizes)
    return [slice(int(e - s), int(e)) for s, e in zip(sizes, ends, strict=True)]


def layout(n: int, velocity: bool, torque: bool, linear: bool = False,
           models: int = 1, two_row_jerk: bool = False) -> OcpLayout:
    lifted = torque and not linear
    n_a, n_x = 3 * (n - 1), (6 * (n - 1) if lifted else 0)
    _, a, z, slack, wait, x = _slices([1, n_a, 6 * models, 1, 1, n_x])
    n_vel = 0 if not velocity else (3 if lifted else 6) * (n - 1)
    groups = _slices([(6 if two_row_jerk else 3) * n, 6, 6 * models, models, n_x, n_vel,
                      3 * (2 * n - 1) if torque else 0])
    return OcpLayout(n, 3 + 6 * models + n_a + n_x, groups[-1].stop, a, z, slack, wait, x,
                     *groups, two_row_jerk=two_row_jerk)


def model_params(n: int) -> int:
    """Parameters of each model of a band beyond the nominal one (robust OCP): omega at the
    target (3), |J phi_i| at the target (3), zeta (1), z_init (6), z_offset (6), then its
    per-interval modes (PIECE_PARAMS n)."""
    return 19 + PIECE_PARAMS * n


@dataclass
class OcpModel:
    """A built solver and its companions (not picklable: rebuilt per process).

    solver : ca.Function -- nlpsol('ipopt'); inputs x0, p, lbx, ubx, lbg, ubg
    residual : ca.Function -- (w, p) -> (tip amplitude [m] per model (models,), energy [J])
        as the NLP sees them
    lay : OcpLayout; build_s : float, [s]
    """

    solver: ca.Function
    residual: ca.Function
    lay: OcpLayout
    build_s: float


def _cmul(a, b):
    return (a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0])


def _cdiv(a, b):
    den = b[0] ** 2 + b[1] ** 2
    return ((a[0] * b[0] + a[1] * b[1]) / den, (a[1] * b[0] - a[0] * b[1]) / den)


def _interval_transition(xr, xi, h):
    """E = e^x, alpha = h (phi1 - phi2), beta = h phi2 at x = lambda h = xr + i xi, as (re, im)
    pairs, in closed form only: |x| = w h is at least ~1e-2 for the arm's modes (>= 60 rad/s)
    on any move the NLP sees (the shortest, 1e-9 rad, lasts ~2.5 ms over 16 intervals), where
    the closed form loses < 1e-10 to cancellation; the series branch doubled the cost of the
    per-interval recursion (an SX if_else evaluates both branches)."""
    e = ca.exp(xr)
    ex = (e * ca.cos(xi), e * ca.sin(xi))
    x = (xr, xi)
    phi1 = _cdiv((ex[0] - 1, ex[1]), x)
    phi2 = _cdiv((ex[0] - 1 - xr, ex[1] - xi), _cmul(x, x))
    return ex, (h * (phi1[0] - phi2[0]), h * (phi1[1] - phi2[1])), (h * phi2[0], h * phi2[1])


def _arrival_state(pieces, omega, zeta, z_init, acc, h_phys, f_scale, n):
    """The NLP's modal state at arrival (in the target's modes, over z_ref) of one model: per
    mode (Re z_i, Im z_i), propagated interval by interval from z_init (`ocp_modes`)."""
    zs = [(z_init[2 * i], z_init[2 * i + 1]) for i in range(3)]
    root = ca.sqrt(1 - zeta**2)
    for k in range(n):
        om_k = pieces[0:3, k]
        part_k = ca.reshape(pieces[3:12, k], 3, 3).T
        remap_k = ca.reshape(pieces[12:21, k], 3, 3).T
        f0 = -(part_k @ acc[k].T) * f_scale
        f1 = -(part_k @ acc[k + 1].T) * f_scale
        etas, eta_ds = [], []
        for i in range(3):
            sig_i, wd_i = zeta * om_k[i], om_k[i] * root
            ex, alpha, beta = _interval_transition(-sig_i * h_phys, wd_i * h_phys, h_phys)
            zr = ex[0] * zs[i][0] - ex[1] * zs[i][1] + alpha[0] * f0[i] + beta[0] * f1[i]
            zi = ex[0] * zs[i][1] + ex[1] * zs[i][0] + alpha[1] * f0[i] + beta[1] * f1[i]
            eta = zi / wd_i
            etas.append(eta)
            eta_ds.append(zr - sig_i * eta)
        eta_v, eta_dv = remap_k @ ca.vertcat(*etas), remap_k @ ca.vertcat(*eta_ds)
        nxt = pieces[0:3, k + 1] if k + 1 < n else omega
        zs = [(eta_dv[i] + zeta * nxt[i] * eta_v[i], nxt[i] * root * eta_v[i]) for i in range(3)]
    return zs


def _torque_function(robot: RobotModel):
    """tau(q, qd, qdd) as SX: the CasADi Lagrangian at q1 = 0 when the torque does not depend
    on q1 (joint 1 about the gravity axis), else at the full pose."""
    dyn = casadi_dynamics(robot)
    rng = np.random.default_rng(0)
    states = rng.uniform(-2, 2, size=(8, 3, 3))
    shifted = states.copy()
    shifted[:, 0, 0] = rng.uniform(-3, 3, size=8)
    ref = np.array([dyn.inverse_dynamics(*s).full().ravel() for s in states])
    moved = np.array([dyn.inverse_dynamics(*s).full().ravel() for s in shifted])
    if not np.allclose(ref, moved, rtol=1e-12, atol=1e-9 * max(1.0, np.abs(ref).max())):
        return dyn.inverse_dynamics

    def at_q1_zero(q, qd, qdd):
        return dyn.inverse_dynamics(ca.vertcat(0, q[1], q[2]), qd, qdd)

    return at_q1_zero


def torque_points(n: int) -> np.ndarray:
    """Where the torque rows sit, as fractions of the move time: knots 1 .. n-1, then the
    interval midpoints 0 .. n-1; shape (2n - 1,)."""
    return np.concatenate([np.arange(1, n), np.arange(n) + 0.5]) / n


def build(robot: RobotModel, n: int, velocity: bool = True, torque: bool = True,
          ipopt_options: dict | None = None, exact_torque_hessian: bool = False,
          linear_torque: bool = False, n_models: int = 1, two_row_jerk: bool = False,
          compiled: bool = False) -> OcpModel:
    """Build the parametric NLP (module docstring) for `robot` with `n` intervals; `velocity`
    and `torque` include those constraint groups. With `linear_torque` the torque rows are
    M_j qdd_j + b_j at the `torque_points`, M_j (3, 3) and b_j (3,) parameters appended to p
    (12 per point, row-major M then b): the dynamics linearised about a previous iterate.
    With `n_models` > 1 the residual bound holds in n_models - 1 further models too (a band's,
    `model_params` each, before the linearised rows), each with its own Z and bound row.
    With `compiled` the solver's functions come from their compiled library where there is
    one (`planner.motion.compiled`)."""
    started = time.perf_counter()
    linear = torque and linear_torque
    lay = layout(n, velocity, torque, linear, n_models, two_row_jerk)
    w = ca.SX.sym("w", lay.n_w)
    n_lin = 12 * (2 * n - 1) if linear else 0
    n_band = (n_models - 1) * model_params(n)
    p = ca.SX.sym("p", N_PARAMS + PIECE_PARAMS * n + n_band + n_lin)
    ps = {k: p[s] for k, s in param_slices().items()}
    t_s = w[0]
    h = t_s / n
    a_in = ca.reshape(w[lay.a], 3, n - 1).T  # (n-1, 3)
    acc = [ca.SX.zeros(1, 3)] + [a_in[k, :] for k in range(n - 1)] + [ca.SX.zeros(1, 3)]
    kappa = ps["kappa"].T

    jerk = [(acc[k + 1] - acc[k]) / h for k in range(n)]
    if two_row_jerk:  # the limit on the knot difference, two rows linear in w (the retry's)
        g_jerk = ca.vertcat(*[ca.horzcat(acc[k + 1] - acc[k] - kappa * h,
                                         acc[k + 1] - acc[k] + kappa * h).T for k in range(n)])
    else:  # the jerk over the jerk limit, one two-sided row per interval and joint, in [-1, 1]
        g_jerk = ca.vertcat(*[((acc[k + 1] - acc[k]) / (kappa * h)).T for k in range(n)])
    g_end = ca.vertcat(
        sum(acc[1:n]).T,
        (h**2 * sum((n - m) * acc[m] for m in range(1, n))).T,
    )

    # modal state at arrival: interval by interval with the modes of the pose the arm is at
    # (`ocp_modes`: omega_k, P_k, R_k per interval), from the departure state z_init; in the
    # nominal model, then in each further model of a band (robust OCP: the bound holds in all)
    h_phys = h * ps["t_ref"]
    f_scale = ps["scale"] / ps["t_ref"] ** 2 / ps["z_ref"]
    at = N_PARAMS + PIECE_PARAMS * n
    models = [(ps["omega"], ps["mode_tip"], ps["zeta"], ps["z_init"], ps["z_offset"],
               p[N_PARAMS:at])]
    for _ in range(n_models - 1):
        blk = p[at : at + model_params(n)]
        models.append((blk[0:3], blk[3:6], blk[6], blk[7:13], blk[13:19], blk[19:]))
        at += model_params(n)
    z_rows, tips, energy = [], [], 0
    slack = w[lay.slack.start]
    for m, (omega, mode_tip, zeta, z_init, z_offset, piece_p) in enumerate(models):
        zs = _arrival_state(ca.reshape(piece_p, PIECE_PARAMS, n), omega, zeta, z_init, acc,
                            h_phys, f_scale, n)
        sigma = zeta * omega
        wd = omega * ca.sqrt(1 - zeta**2)
        tip = 0
        for i in range(3):
            zr = zs[i][0] + z_offset[2 * i]
            zi = zs[i][1] + z_offset[2 * i + 1]
            zw_r = w[lay.z.start + 6 * m + 2 * i]
            zw_i = w[lay.z.start + 6 * m + 2 * i + 1]
            z_rows += [zw_r - zr, zw_i - zi]
            zr_phys, zi_phys = zw_r * ps["z_ref"], zw_i * ps["z_ref"]
            # at the first blow, the wait after arrival later: each mode decays by e^{-sigma tau}
            decay = ca.exp(-sigma[i] * w[lay.wait.start] * ps["t_ref"])
            tip += mode_tip[i] * decay * ca.sqrt(
                (zr_phys**2 + zi_phys**2) / wd[i] ** 2 + ps["eps"][i] ** 2
            )
            if m == 0:  # the energy term: the nominal model's
                eta = zi_phys / wd[i]
                eta_d = (-sigma[i] * zi_phys + wd[i] * zr_phys) / wd[i]
                energy += 0.5 * decay**2 * (eta_d**2 + omega[i] ** 2 * eta**2)
        tips.append(tip)
    g_modal = ca.vertcat(*z_rows)
    tip = ca.vertcat(*tips)
    g_res = tip / ps["tol"] - slack

    groups = [g_jerk, g_end, g_modal, g_res]
    if lay.lifted:
        xs = ca.reshape(w[lay.x], 6, n - 1).T
        pos = [ca.SX.zeros(1, 3)] + [xs[k, 0:3] for k in range(n - 1)]
        vel = [ca.SX.zeros(1, 3)] + [xs[k, 3:6] for k in range(n - 1)]
        lift = []
        for k in range(1, n):
            lift.append((vel[k] - vel[k - 1] - h * (acc[k - 1] + acc[k]) / 2).T)
            lift.append((pos[k] - pos[k - 1] - h * vel[k - 1]
                         - h**2 * (acc[k - 1] / 3 + acc[k] / 6)).T)
        groups.append(ca.vertcat(*lift))
    if velocity and lay.lifted:  # qd~_k itself is bounded as a variable
        groups.append(ca.vertcat(*[(vel[k] + acc[k] * h / 2).T for k in range(1, n)]))
    elif velocity:  # qd~_k = h~ (S_{k-1} + a~_k / 2), qd~_k + a~_k h~ / 2 = h~ S_k
        cum, rows = ca.SX.zeros(1, 3), []
        for k in range(1, n):
            rows.append(ca.horzcat(h * (cum + acc[k] / 2), h * (cum + acc[k])).T)
            cum = cum + acc[k]
        groups.append(ca.vertcat(*rows))
    if linear:
        lin = ca.reshape(p[N_PARAMS + PIECE_PARAMS * n + n_band :], 12, 2 * n - 1)  # M_j, then b_j
        points = [acc[k] for k in range(1, n)] + [(acc[k] + acc[k + 1]) / 2 for k in range(n)]
        rows = []
        for j, a_p in enumerate(points):
            m_j = ca.reshape(lin[0:9, j], 3, 3).T
            qddot = ps["scale"] / ps["t_ref"] ** 2 * a_p.T
            rows.append((m_j @ qddot + lin[9:12, j]) / ps["tau_max"])
        groups.append(ca.vertcat(*rows))
    elif torque:
        inverse_dynamics = _torque_function(robot)

        def tau(p_, v_, a_):
            q = ps["q0"] + ps["scale"] * p_.T
            return inverse_dynamics(
                q, ps["scale"] / ps["t_ref"] * v_.T, ps["scale"] / ps["t_ref"] ** 2 * a_.T
            ) / ps["tau_max"]

        rows = [tau(pos[k], vel[k], acc[k]) for k in range(1, n)]
        for k in range(n):  # interval midpoints, from the left knot (exact for linear qdd)
            rows.append(tau(
                pos[k] + vel[k] * h / 2 + h**2 * (5 * acc[k] + acc[k + 1]) / 48,
                vel[k] + h * (3 * acc[k] + acc[k + 1]) / 8,
                (acc[k] + acc[k + 1]) / 2,
            ))
        groups.append(ca.vertcat(*rows))
    g = ca.vertcat(*groups)

    jerk_sq = sum(ca.sumsqr(jerk[k] / kappa) for k in range(n)) * h  # int (j/j_max)^2 dt~
    objective = (
        t_s
        + w[lay.wait.start]
        + ps["w_vib"] * energy / ps["e_tol"]
        + ps["w_jerk"] * jerk_sq
        + ps["w_slack"] * slack
    )
    opts = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.tol": 1e-5,
        "ipopt.constr_viol_tol": 1e-6,  # the arrival is made exact afterwards (projection)
        "ipopt.max_iter": 250,  # moves that cancel a carried ringing need more than 100
        # the warm start is near the optimum: start the barrier low and decrease it
        # monotonically (the adaptive rule spent half of each solve choosing mu), keep the
        # point as given
        "ipopt.mu_strategy": "monotone",
        "ipopt.mu_init": 1e-4,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.bound_relax_factor": 0.0,
        # MUMPS is most of an iteration on these small KKT systems: without its scaling and
        # permutation passes, with AMD ordering, and refining a step only when its residual
        # asks for it, the same iteration counts took 9 % fewer instructions (the 100-hole
        # grid's first 60 legs: 8.95e9 -> 8.14e9, `perf stat -e instructions`)
        "ipopt.mumps_scaling": 0,
        "ipopt.mumps_permuting_scaling": 0,
        "ipopt.mumps_pivot_order": 0,
        "ipopt.min_refinement_steps": 0,
        "error_on_fail": False,
        # the multipliers of the bounds and parameters are never read: skip computing them
        "calc_lam_p": False,
        "calc_lam_x": False,
    }
    opts.update(ipopt_options or {})
    if torque and not linear and not exact_torque_hessian:
        # the Hessian of the Lagrangian without the torque rows' curvature (their first
        # derivatives stay exact): the torque Hessian is most of the cost, and IPOPT converges
        # with this approximation (slower only while torque constraints are active)
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", lay.n_g)
        keep = ca.vertcat(*groups[:-1])
        lag = lam_f * objective + ca.dot(lam_g[: keep.shape[0]], keep)
        hess = ca.triu(ca.hessian(lag, w)[0])
        opts["hess_lag"] = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess],
                                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    solver = ca.nlpsol("ocp", "ipopt", {"x": w, "p": p, "f": objective, "g": g}, opts)
    if compiled:  # the same functions as machine code, where `rivetplan solvers compile` ran
        solver = compiled_nlp.load(solver, opts)
    residual = ca.Function("residual", [w, p], [tip, energy])
    model = OcpModel(solver, residual, lay, time.perf_counter() - started)
    logger.info("built the OCP (N = %d, velocity %s, torque %s, %d models: %d variables, %d "
                "constraints) in %.2f s", n, velocity, torque, n_models, lay.n_w, lay.n_g,
                model.build_s)
    return model


def pack_params(**values) -> np.ndarray:
    """The parameter vector from named values (see PARAMS)."""
    p = np.empty(N_PARAMS)
    for name, sl in param_slices().items():
        p[sl] = np.ravel(values[name])
    return p


def modal_coefficients(omega, zeta: float, h: float):
    """One interval's modal transition in numpy: E, alpha, beta, each complex (3,) (omega (3,)
    [rad/s], h [s]): z_{k+1} = E z_k + alpha f_k + beta f_{k+1}, as in the NLP."""
    omega = np.asarray(omega, dtype=float)
    lam = -zeta * omega + 1j * omega * np.sqrt(1 - zeta**2)
    x = lam * h
    ex = np.exp(x)
    small = np.abs(x) < SERIES_BELOW
    xs = np.where(small, 1.0, x)
    phi1, phi2 = (ex - 1) / xs, (ex - 1 - x) / xs**2
    if small.any():  # the series only where needed (most calls have no such interval)
        xm = x[small]
        phi1[small] = 1 + xm / 2 + xm**2 / 6 + xm**3 / 24 + xm**4 / 120 + xm**5 / 720
        phi2[small] = 0.5 + xm / 6 + xm**2 / 24 + xm**3 / 120 + xm**4 / 720 + xm**5 / 5040
    return ex, h * (phi1 - phi2), h * phi2


def arrival_coefficients(omega, zeta: float, h, n: int) -> np.ndarray:
    """c, complex (..., n - 1, 3) for intervals h [s] of shape (...): z_N,i = sum_m
    c[m-1, i] f_m,i for the knot forcing f_1 .. f_{n-1}."""
    h = np.asarray(h, dtype=float)[..., None]
    ex, alpha, beta = modal_coefficients(omega, zeta, h)  # (..., 3)
    steps = (n - 1 - np.arange(1, n))[:, None]  # (n-1, 1)
    return ex[..., None, :] ** steps * (alpha + beta * ex)[..., None, :]
