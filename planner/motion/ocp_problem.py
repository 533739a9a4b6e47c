"""One OCP move: its parameters and bounds for the cached NLPs (`ocp_model`), its warm start,
the staged solve (lazy torque and joint range), and the exact arrival projection.

The NLP variants are cached per process (`get_model`), keyed by the robot's rigid-body
dynamics, the grid size, the constraint groups and the IPOPT options.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from dynamics.errors import InfeasibleMotionError, LimitViolation
from dynamics.rigid_body import casadi_dynamics, mapped_torque_gravity
from dynamics.robot import RobotModel, model_key
from planner.motion import ocp_model, ocp_modes
from planner.motion.band_models import (
    arrival_states,
    move_models,
    path_modes_over,
    worst_envelope,
    worst_wait,
)
from planner.motion.base import finish, infeasible
from planner.motion.move import Arrival, Move, Profile, fast_target_modes, residual_of
from planner.motion.request import MoveRequest

if TYPE_CHECKING:
    from dynamics.response import TargetModes
    from planner.motion.ocp import OcpBackend

logger = logging.getLogger(__name__)

BOUND_SHRINK = 1e-6  # velocity and acceleration bounds sit this far (relative) inside
JERK_SHRINK = 1e-5  # the jerk rows (linear, IPOPT may violate them by 1e-6) sit this far inside
SMOOTHING = 0.02  # the residual bound is conservative by at most this fraction of the tol
SLACK_PRICE_S = 1.0  # [s] per tolerance of residual above the bound (an exact penalty)
LINEAR_ROUNDS = 3  # re-linearisations of the torque rows before the exact NLP
MARGIN_RETRIES = 2  # re-solves with a wider torque margin after a torque violation
# the warm start may exceed the jerk and acceleration limits by this factor: IPOPT restores
# them from a start nearer the optimum's time (nominal moves: 1.2 against 1.0 took IPOPT's
# iterations on 737 legs of four plans from 19,558 to 18,042 and fired 2.2 s sooner over
# them; robust moves keep 1.0, see `solve_lazy_torque`)
START_SLACK = 1.2
ROBUST_START_SLACK = 1.0
VELOCITY_NEAR = 0.9  # ruckig's peak |qd| / limit from which the velocity rows start in the NLP
GUESS_CHUNK = 6  # move times of the warm start's grid tried at once
# ruckig's residual in the NLP's model (its qdd on the grid, the modes along its path) above
# this many residual bounds: not checked under the model of record (on 639 legs of three plans
# the exact residual was 0.26-3.4x the screened one; a move screened out wrongly is only
# solved by the OCP instead of returned as it is)
WARM_SCREEN = 10.0
REFINE_FIRST_WAIT_S = 0.05  # [s] planned waits above this try the fine LP before a round
MODEL_ROUNDS = 3  # re-solves with the NLP's vibration model corrected to the model of record
_MODELS: dict[tuple, ocp_model.OcpModel] = {}
_METRICS: dict[int, np.ndarray] = {}


def _pairs(z: np.ndarray) -> np.ndarray:
    """Complex (3,) -> (Re z_0, Im z_0, Re z_1, ...), (6,)."""
    return np.stack([z.real, z.imag], axis=-1).ravel()


def _jerk_metric_inverse(n: int) -> np.ndarray:
    """Inverse of D^T D for the knot accelerations (3 (n-1),), D their differences (the jerk,
    with a~_0 = a~_N = 0), joints interleaved as in w: the least-change-of-jerk metric."""
    if n not in _METRICS:
        d = np.zeros((n, n - 1))
        d[np.arange(n - 1), np.arange(n - 1)] = 1.0
        d[np.arange(1, n), np.arange(n - 1)] = -1.0
        q1 = np.linalg.inv(d.T @ d)
        _METRICS[n] = np.kron(q1, np.eye(3))
    return _METRICS[n]


def _dynamics_key(robot: RobotModel) -> str:
    """The rigid-body numbers the NLPs depend on, as a cache key."""
    return model_key(robot, ("masses", "lengths", "com", "inertia", "gravity"))


TORQUE_MODES = ("none", "linear", "exact")


def _refined(move: Move, refine) -> Move:
    """A torque stage's validated move, or the move `refine` gives for it (None: keep it)."""
    better = None if refine is None else refine(move)
    return move if better is None else better


def compiled_variant(torque: str, ipopt: tuple = (), models: int = 1) -> bool:
    """Whether get_model loads this variant's compiled library when there is one
    (`planner.motion.compiled`): the nominal NLPs without the exact torque rows and with the
    default options, i.e. nearly every solve (the 100-hole grid: 105 of 105; the flat
    example: 256 of 256), and whose functions do not depend on the robot (the modes and the
    linearised torque rows are parameters). The others are interpreted."""
    return torque != "exact" and not ipopt and models == 1


def get_model(robot: RobotModel, n: int, velocity: bool, torque: str,
              ipopt: tuple = (), models: int = 1, interpreted: bool = False,
              ) -> ocp_model.OcpModel:
    """The cached NLP for this robot's rigid-body dynamics, grid size, constraint groups and
    IPOPT options (built on first use in each process). torque: "none", "linear" (the torque
    rows linearised about an iterate, parameters) or "exact" (the CasADi dynamics, lifted
    knot states). The pseudo-option "exact_torque_hessian" gives the exact variant the
    torque rows' curvature in its Hessian, "two_row_jerk" the jerk limit as two linear rows
    (`ocp_model.build`). models > 1: the robust variant (the residual
    bounded in models - 1 further models, `ocp_model.build`). A `compiled_variant` loads its
    compiled library where there is one; `interpreted` builds a fresh interpreted NLP, not
    cached (what `rivetplan solvers compile` compiles)."""
    key = (_dynamics_key(robot), n, velocity, torque, ipopt, models)
    model = None if interpreted else _MODELS.get(key)
    if model is None:
        opts = dict(ipopt)
        exact = bool(opts.pop("exact_torque_hessian", False))
        two_row_jerk = bool(opts.pop("two_row_jerk", False))
        model = ocp_model.build(
            robot, n, velocity, torque != "none", opts, exact, linear_torque=torque == "linear",
            n_models=models, two_row_jerk=two_row_jerk,
            compiled=not interpreted and compiled_variant(torque, ipopt, models),
        )
        if not interpreted:
            _MODELS[key] = model
    return model


class MoveProblem:
    """One move's parameters, bounds and warm start for the cached NLPs, and its solve."""

    def __init__(self, backend: OcpBackend, request: MoveRequest, warm: Profile,
                 tm: TargetModes | None = None):
        """backend : OcpBackend (its configuration); warm : ruckig's time-optimal profile;
        tm : the target's modes, if the caller has them (`fast_target_modes`)."""
        self.backend, self.request, self.warm = backend, request, warm
        self.n = backend.n_intervals
        lim, opt = request.limits, request.options
        self.q0 = request.current_q
        delta = request.distance
        self.scale = float(np.max(np.abs(delta)))
        self.t_ref = warm.duration
        self.tm = tm if tm is not None else fast_target_modes(request.robot, request.target_q)
        tip = self.tm.mode_tip
        tol = opt.settle_tolerance_m
        # scales: the first mode's, unless the tip hardly sees it (then the most visible one);
        # a mode the tip does not see at all gets a nominal scale (its amplitude costs nothing)
        visible = tip > 1e-9 * max(float(tip.max()), 1e-300)
        ref = 0 if visible[0] else int(np.argmax(tip))
        tip_ref = float(tip[ref]) if tip[ref] > 0 else 1.0
        self.e_tol = 0.5 * self.tm.omega[ref] ** 2 * (tol / tip_ref) ** 2
        self.z_ref = tol * self.tm.omega[ref] / tip_ref
        eps_tip = np.where(visible, tip, tip_ref)
        self.kappa = lim.jerk * self.t_ref**3 / self.scale
        self.delta_scaled = delta / self.scale
        self.position_margin = 0.0  # [rad], widened after a joint-range violation
        self.a_scale = self.t_ref**2 / self.scale  # physical qdd -> a~
        period = 2 * math.pi / self.tm.omega[0]
        self.t_max = self.t_ref + max(self.t_ref, 2.0 * period)  # [s]
        # any rest-to-rest move of time T within the acceleration and jerk limits peaks below
        # a T / 2 - a^2 / (2 j): without a chance of reaching the limit, leave velocity out
        peak = lim.acceleration * self.t_max / 2 - lim.acceleration**2 / (2 * lim.jerk)
        self.velocity = bool(np.any(peak >= lim.velocity * (1 - BOUND_SHRINK)))
        # ... and where it could, take the velocity rows (dense in a~: they double an IPOPT
        # iteration's cost) only if ruckig's time-optimal move comes near the limit; otherwise
        # they are added when the validator finds the move too fast (`_attempt`)
        if self.velocity:  # a prediction only: the validator has the last word
            t = np.linspace(0.0, warm.duration, 65)
            ruckig_peak = np.abs(warm.evaluate(t)[1]).max(axis=0) / lim.velocity
            self.velocity = bool(np.any(ruckig_peak >= VELOCITY_NEAR))
        self.params = ocp_model.pack_params(
            q0=self.q0,
            scale=self.scale,
            t_ref=self.t_ref,
            delta=self.delta_scaled,
            kappa=self.kappa * (1.0 - JERK_SHRINK),
            tau_max=lim.torque * (1.0 - backend.torque_margin),
            omega=self.tm.omega,
            participation=self.tm.participation,
            mode_tip=tip,
            zeta=opt.zeta,
            tol=tol,
            eps=SMOOTHING * tol / (3.0 * eps_tip),
            e_tol=self.e_tol,
            z_ref=self.z_ref,
            w_vib=opt.vibration_weight_s / self.t_ref,
            w_jerk=opt.jerk_weight,
            w_slack=SLACK_PRICE_S / self.t_ref,
            z_init=np.zeros(6),
            z_offset=np.zeros(6),
        )
        # the models the residual is bounded in: the nominal one, then a band's (robust)
        self.models = move_models(request, self.tm)
        blocks = [np.zeros(ocp_modes.PIECE_PARAMS * self.n)]  # the modes along the path
        for m in range(1, self.models.count):
            blk = np.zeros(ocp_model.model_params(self.n))
            tm_m = self.models.targets[m]
            blk[0:3], blk[3:6], blk[6] = tm_m.omega, tm_m.mode_tip, self.models.zetas[m]
            blocks.append(blk)
        self.params = np.concatenate([self.params, *blocks])
        self._states: tuple | None = None  # (profile, exact arrival states (K, 6))
        self._ruckig_grid: np.ndarray | None = None  # `_ruckig_on_grid`
        self.set_path(warm)  # ruckig's path, until the OCP has a move of its own

    def set_path(self, profile: Profile) -> None:
        """Take the NLP's modes along the path from `profile` (and the departure state in the
        first interval's modes), in every model."""
        frac = (np.arange(self.n) + 0.5) / self.n
        q_mid = profile.evaluate(frac * profile.duration)[0]
        paths = path_modes_over(self.request.robot, q_mid, self.models.stiffnesses)
        for m, modes in enumerate(paths):
            pieces, z_init, _ = self._slices(m)
            self.params[pieces] = ocp_modes.piece_params(modes, self.models.targets[m])
            self.params[z_init] = _pairs(self.departure_z(m) / self.z_ref)

    def _slices(self, m: int) -> tuple[slice, slice, slice]:
        """Where model m's per-interval modes, departure state and correction sit in params."""
        n_p = ocp_modes.PIECE_PARAMS * self.n
        if m == 0:
            sl = ocp_model.param_slices()
            return (slice(ocp_model.N_PARAMS, ocp_model.N_PARAMS + n_p), sl["z_init"],
                    sl["z_offset"])
        at = ocp_model.N_PARAMS + n_p + (m - 1) * ocp_model.model_params(self.n)
        return slice(at + 19, at + 19 + n_p), slice(at + 7, at + 13), slice(at + 13, at + 19)

    @property
    def _pieces(self) -> slice:
        return self._slices(0)[0]

    def departure_z(self, m: int = 0) -> np.ndarray:
        """Model m's departure state (d, d') in the first interval's modes as the NLP's
        z = eta' + sigma eta + i w_d eta, complex (3,)."""
        x0 = self.models.states[m]
        om, part, _ = ocp_modes.unpack(self.params[self._slices(m)[0]], self.n)
        return ocp_modes.to_z(om[0], self.models.zetas[m], part[0] @ x0[:3], part[0] @ x0[3:])

    def offset_z(self, m: int = 0) -> np.ndarray:
        """Model m's correction d of the arrival state, complex (3,) (physical)."""
        v = self.params[self._slices(m)[2]] * self.z_ref
        return v[0::2] + 1j * v[1::2]

    def modal_map(self, t_scaled, m: int = 0):
        """Model m's arrival state's dependence on the knot accelerations for move times T~
        (K,): (G complex (K, 3 (N-1), 3): per unit a~ (row-major), and the part that does not
        depend on them, complex (K, 3): the departure state carried along, plus the
        correction)."""
        t_scaled = np.atleast_1d(np.asarray(t_scaled, dtype=float))
        gain, carried = ocp_modes.arrival_gain(self.params[self._slices(m)[0]],
                                               self.models.targets[m].omega,
                                               self.models.zetas[m], t_scaled / self.n * self.t_ref,
                                               self.departure_z(m))
        return gain / self.a_scale, carried + self.offset_z(m)

    def warm_start_gap(self) -> float | None:
        """Relative objective gap of ruckig's move if it satisfies the residual bound, and that
        gap is below skip_gap; else None (T >= ruckig's time bounds the OCP's objective)."""
        opt = self.request.options
        bound = opt.residual_fraction * opt.settle_tolerance_m
        # screened first in the NLP's own model (cheap): a move that starts in a ringing
        # seldom arrives anywhere near the bound without the OCP
        a = self._ruckig_on_grid()
        wd = self.tm.omega * math.sqrt(1 - opt.zeta**2)
        if float(self.tm.mode_tip @ (np.abs(self._arrival_z(1.0, a)) / wd)) > WARM_SCREEN * bound:
            return None
        res = residual_of(self.request, self.warm, self.tm)
        if res.tip_amplitude > bound:
            return None
        if self.models.count > 1:  # robust: below the bound in every model
            states = arrival_states(self.models, self.request.robot, self.warm)
            if worst_envelope(self.models, states, 0.0) > (
                    opt.residual_fraction * opt.settle_tolerance_m):
                return None
        jerk_int = float(np.sum(np.diff(self.warm.knots)[:, None]
                                * (self.warm.jerk / self.request.limits.jerk) ** 2))
        extra = opt.vibration_weight_s * res.energy / self.e_tol + opt.jerk_weight * jerk_int
        gap = extra / self.t_ref
        return gap if gap <= self.backend.skip_gap else None

    def bounds(self, lay: ocp_model.OcpLayout):
        lim = self.request.limits
        keep = 1.0 - BOUND_SHRINK
        lbx, ubx = np.full(lay.n_w, -np.inf), np.full(lay.n_w, np.inf)
        lbx[0], ubx[0] = 1.0, self.t_max / self.t_ref
        a_max = np.tile(lim.acceleration * self.a_scale * keep, self.n - 1)
        lbx[lay.a], ubx[lay.a] = -a_max, a_max
        lbx[lay.slack] = 0.0
        lbx[lay.wait], ubx[lay.wait] = 0.0, (self.t_max / self.t_ref
                                             if self.request.options.zeta > 0 else 0.0)
        lbg, ubg = np.zeros(lay.n_g), np.zeros(lay.n_g)
        if lay.two_row_jerk:  # (d - kappa h, d + kappa h) per interval and joint: <= 0, >= 0
            lbg[lay.g_jerk] = np.tile(np.r_[np.full(3, -np.inf), np.zeros(3)], self.n)
            ubg[lay.g_jerk] = np.tile(np.r_[np.zeros(3), np.full(3, np.inf)], self.n)
        else:  # jerk / jerk limit per interval and joint
            lbg[lay.g_jerk], ubg[lay.g_jerk] = -1.0, 1.0
        end = np.concatenate([np.zeros(3), self.delta_scaled])
        lbg[lay.g_end], ubg[lay.g_end] = end, end
        frac = self.request.options.residual_fraction
        lbg[lay.g_res], ubg[lay.g_res] = -np.inf, (frac if math.isfinite(frac) else np.inf)
        v = lim.velocity * self.t_ref / self.scale * keep
        n_vel = lay.g_vel.stop - lay.g_vel.start
        if n_vel:
            lbg[lay.g_vel], ubg[lay.g_vel] = -np.tile(v, n_vel // 3), np.tile(v, n_vel // 3)
        if lay.lifted:
            robot = self.request.robot
            pm = self.position_margin  # [rad] inside the joint range at the knots
            lo = np.concatenate([(robot.joint_min + pm - self.q0) / self.scale, -v])
            hi = np.concatenate([(robot.joint_max - pm - self.q0) / self.scale, v])
            lbx[lay.x], ubx[lay.x] = np.tile(lo, self.n - 1), np.tile(hi, self.n - 1)
        lbg[lay.g_tau], ubg[lay.g_tau] = -1.0, 1.0
        return lbx, ubx, lbg, ubg

    # -- warm start ---------------------------------------------------------------------------
    def _constraints(self, t_scaled: np.ndarray):
        """The linear equalities of an exact, residual-free arrival (at rest, on target, z = 0
        in every model) for each fixed T~ of t_scaled (K,): matrices (K, 6 + 6 M, 3 (N-1))
        over a~ (row-major), the right-hand sides (K, 6 + 6 M) and each model's `modal_map`, M
        models. Rows: the arrival
        (6), modes 1 and 2 of every model (4 M), then the top mode of every model (2 M)."""
        n, k, n_m = self.n, t_scaled.size, self.models.count
        h = t_scaled / n  # (K,)
        m = np.arange(1, n)
        rows = 6 + 6 * n_m
        cmat = np.zeros((k, rows, n - 1, 3))
        for j in range(3):
            cmat[:, 2 * j, :, j] = 1.0
            cmat[:, 2 * j + 1, :, j] = h[:, None] ** 2 * (n - m)
        cmat = cmat.reshape(k, rows, 3 * (n - 1))
        rhs = np.zeros((k, rows))
        rhs[:, 1:6:2] = self.delta_scaled
        maps = [self.modal_map(t_scaled, mi) for mi in range(n_m)]
        for mi, (gain, carried) in enumerate(maps):  # cancel what each model carries
            for i in range(3):
                at = 6 + 4 * mi + 2 * i if i < 2 else 6 + 4 * n_m + 2 * mi
                cmat[:, at], cmat[:, at + 1] = gain[:, :, i].real, gain[:, :, i].imag
                rhs[:, at], rhs[:, at + 1] = -carried[:, i].real, -carried[:, i].imag
        return cmat, rhs, maps

    def _ruckig_on_grid(self) -> np.ndarray:
        """ruckig's knot accelerations on the grid, scaled, at T~ = 1: (N - 1, 3) (computed
        once: the warm-start screen and the initial guess both read it; not to be modified)."""
        if self._ruckig_grid is None:
            t = np.linspace(0.0, self.warm.duration, self.n + 1)[1:-1]
            self._ruckig_grid = self.warm.evaluate(t)[2] * self.a_scale
        return self._ruckig_grid

    def torque_scale(self, samples: int = 48, margin: float = 0.03) -> float:
        """ruckig's time scale for torque on a coarse grid, with a margin: > 1 predicts that
        the OCP's move needs the torque constraints (t -> k t: tau = G + (tau - G) / k^2)."""
        t = np.linspace(0.0, self.warm.duration, samples)
        q, qd, qdd, _ = self.warm.evaluate(t)
        # the CasADi twin: a prediction only; the validator uses Newton-Euler
        tau, g = (x.full().T for x in mapped_torque_gravity(self.request.robot, samples)(
            q.T, qd.T, qdd.T))
        d = tau - g
        cap = self.request.limits.torque * (1.0 - margin)
        room = np.where(d > 0, cap - g, cap + g)
        if np.any(room <= 0):
            return math.inf
        need = float((np.abs(d) / room).max())
        return 1.0 if need <= 1.0 else math.sqrt(need)

    def initial_guess(self, lay: ocp_model.OcpLayout, t_min: float = 1.0,
                      ) -> tuple[np.ndarray, float]:
        """ruckig's accelerations, slowed to T~ >= t_min and moved (least change of jerk) onto
        an exact, residual-free arrival, at the smallest T~ of a grid where that keeps the
        jerk and acceleration within START_SLACK (robust: ROBUST_START_SLACK) of the limits;
        -> (w0, T~)."""
        base = self._ruckig_on_grid()
        n = self.n
        t_top = self.t_max / self.t_ref
        grid = np.concatenate([np.linspace(1.0, 1.5, 26)[1:], np.linspace(1.5, t_top, 12)[1:]])
        grid = grid[(grid <= t_top) & (grid >= t_min)]
        if grid.size == 0:
            grid = np.array([min(max(t_min, 1.0), t_top)])
        slack = START_SLACK if self.models.count == 1 else ROBUST_START_SLACK
        qinv = _jerk_metric_inverse(n)  # (3(n-1), 3(n-1))
        # the grid in chunks from the fastest: most moves find their start in the first one.
        # Two kinds of start at each T~: every mode cancelled on arrival, or the top mode left
        # to ring out during the wait (cancelling it may need far more jerk than waiting costs);
        # the start with the earliest estimated first blow T~ + tau~ wins
        opt = self.request.options
        wd = [t.omega * math.sqrt(1 - z**2)
              for t, z in zip(self.models.targets, self.models.zetas, strict=True)]
        bound = opt.residual_fraction * opt.settle_tolerance_m
        best = None
        for lo in range(0, grid.size, GUESS_CHUNK):
            part = grid[lo : lo + GUESS_CHUNK]
            cmat_all, rhs_all, maps = self._constraints(part)
            a0 = base.ravel()[None, :] / part[:, None] ** 2  # (K, 3(n-1))
            for rows in (6 + 6 * self.models.count, 6 + 4 * self.models.count):
                cmat, rhs = cmat_all[:, :rows], rhs_all[:, :rows]
                cq = cmat @ qinv  # (K, rows, 3(n-1))
                gram = cq @ np.swapaxes(cmat, 1, 2)
                miss = np.einsum("kij,kj->ki", cmat, a0) - rhs
                lagr = np.linalg.solve(gram + 1e-300 * np.eye(rows), miss[..., None])[..., 0]
                a = a0 - np.einsum("kij,ki->kj", cq, lagr)
                full = np.concatenate([np.zeros((part.size, 1, 3)), a.reshape(-1, n - 1, 3),
                                       np.zeros((part.size, 1, 3))], axis=1)
                jerk = np.abs(np.diff(full, axis=1)) / (part / n)[:, None, None] / self.kappa
                acc = np.abs(full) / (self.request.limits.acceleration * self.a_scale)
                worst = np.maximum(jerk.max(axis=(1, 2)), acc.max(axis=(1, 2)))
                for k in np.flatnonzero(worst <= slack):
                    wait = 0.0
                    for m, (gain, carried) in enumerate(maps):
                        z = carried[k] + a[k] @ gain[k]
                        if math.isfinite(bound):
                            wait = max(wait, self._wait(np.abs(z) / wd[m], bound, m))
                    if best is None or part[k] + wait < best[0]:
                        best = (float(part[k] + wait), float(part[k]), a[k].reshape(n - 1, 3))
            if best is not None:
                break
        if best is not None:
            _, t_scaled, a_start = best
        else:
            t_scaled = float(grid[0])
            a_start = base / t_scaled**2
        return self.assemble(lay, t_scaled, a_start), t_scaled

    def assemble(self, lay: ocp_model.OcpLayout, t_scaled: float, a: np.ndarray,
                 ) -> np.ndarray:
        """w for T~ and a~ (N - 1, 3): the arrival modal state and, if lifted, the knot
        states follow."""
        opt = self.request.options
        frac = opt.residual_fraction
        zs = [self._arrival_z(t_scaled, a, m) for m in range(self.models.count)]
        amps = [np.abs(z) / (t.omega * math.sqrt(1 - zeta**2))
                for z, t, zeta in zip(zs, self.models.targets, self.models.zetas, strict=True)]
        wait = (max(self._wait(amp, frac * opt.settle_tolerance_m, m)
                    for m, amp in enumerate(amps)) if math.isfinite(frac) else 0.0)
        over = 0.0
        for amp, t, zeta in zip(amps, self.models.targets, self.models.zetas, strict=True):
            decay = np.exp(-zeta * t.omega * wait * self.t_ref)
            over = max(over, float(t.mode_tip @ (amp * decay)) / opt.settle_tolerance_m)
        slack = max(0.0, over - frac) if math.isfinite(frac) else 0.0
        z = np.concatenate(zs) / self.z_ref
        parts = [[t_scaled], a.ravel(), np.stack([z.real, z.imag], -1).ravel(), [slack],
                 [wait]]
        if lay.lifted:
            h = t_scaled / self.n
            full = np.vstack([np.zeros(3), a])
            vel = np.cumsum(h * (full[:-1] + full[1:]) / 2, axis=0)
            prev_v = np.vstack([np.zeros(3), vel[:-1]])
            pos = np.cumsum(h * prev_v + h**2 * (full[:-1] / 3 + full[1:] / 6), axis=0)
            parts.append(np.hstack([pos, vel]).ravel())
        return np.concatenate(parts)

    def _wait(self, amp: np.ndarray, bound_m: float, m: int = 0) -> float:
        """tau~: the (scaled) wait until model m's modal amplitudes amp (3,) decay below
        bound_m [m] at the tip, capped at the NLP's bound on tau~."""
        tm = self.models.targets[m]
        sigma = self.models.zetas[m] * tm.omega
        top = self.t_max / self.t_ref if self.request.options.zeta > 0 else 0.0
        grid = np.linspace(0.0, top, 65)
        env = (tm.mode_tip * amp * np.exp(-np.outer(grid * self.t_ref, sigma))).sum(1)
        ok = np.flatnonzero(env <= bound_m)
        return float(grid[ok[0]]) if ok.size else top

    def _arrival_z(self, t_scaled: float, a: np.ndarray, m: int = 0) -> np.ndarray:
        """Model m's arrival state z in the NLP, complex (3,), for T~ and a~ (N - 1, 3)."""
        acc = np.zeros((1, self.n + 1, 3))
        acc[0, 1:-1] = np.asarray(a, dtype=float) / self.a_scale
        z = ocp_modes.propagate_pieces(self.params[self._slices(m)[0]],
                                       self.models.targets[m].omega, self.models.zetas[m],
                                       [t_scaled / self.n * self.t_ref], acc,
                                       self.departure_z(m)[None])
        return z[0, 0] + self.offset_z(m)

    # -- solving ------------------------------------------------------------------------------
    def solve(self, torque: str, w0: np.ndarray | None = None, t_min: float = 1.0,
              lin: np.ndarray | None = None):
        """One IPOPT solve -> (profile, info, w); raises InfeasibleMotionError on failure.
        Without w0 the warm start is `initial_guess(t_min)`; `lin` are the linearised torque
        rows' parameters (torque "linear")."""
        k = self.models.count
        model = get_model(self.request.robot, self.n, self.velocity, torque, self.backend.ipopt,
                          k)
        params = self.params if lin is None else np.concatenate([self.params, lin])
        lay = model.lay
        lbx, ubx, lbg, ubg = self.bounds(lay)
        start_t = None
        if w0 is None:
            w0, start_t = self.initial_guess(lay, t_min)
        retried = False
        for opts in (self.backend.ipopt, self.backend.ipopt + self.backend.retry_ipopt):
            attempt = get_model(self.request.robot, self.n, self.velocity, torque, opts, k)
            solver = attempt.solver
            if attempt.lay != lay:  # the retry's jerk rows are the two-row form
                lbx, ubx, lbg, ubg = self.bounds(attempt.lay)
            sol = solver(x0=w0, p=params, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            stats = solver.stats()
            status = stats.get("return_status", "unknown")
            if status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
                break
            logger.info("ocp: IPOPT %s (torque %s); %s", status, torque,
                        "falling back" if retried else "retrying with the retry options")
            retried = True
        else:
            raise infeasible(self.request, self.backend.name, f"IPOPT: {status}",
                             iterations=stats.get("iter_count"), torque=torque)
        w = np.asarray(sol["x"]).ravel()
        tips, energy = model.residual(w, params)
        tip_nlp, energy_nlp = float(np.max(tips.full())), float(energy)
        t_scaled = float(w[0])
        h = t_scaled * self.t_ref / self.n
        qdd = np.vstack([np.zeros(3), w[lay.a].reshape(self.n - 1, 3) / self.a_scale,
                         np.zeros(3)])
        jerk = project_terminal(np.diff(qdd, axis=0) / h, h, self.request.distance)
        profile = integrate(self.q0, jerk, h)
        info = {
            "ipopt_status": status,
            "ipopt_retried": retried,
            "iterations": int(stats.get("iter_count", -1)),
            "torque_constraints": torque != "none",
            "torque_mode": torque,
            "velocity_constraints": self.velocity,
            "t_ruckig_s": self.t_ref,
            "time_ratio": t_scaled,
            "start_time_ratio": start_t,
            "objective": float(sol["f"]),
            "residual_tip_nlp_m": tip_nlp,
            "residual_energy_nlp_j": energy_nlp,
            "residual_slack": float(w[lay.slack][0]),
            "wait_nlp_s": float(w[lay.wait][0]) * self.t_ref,
        }
        return profile, info, w

    def _attempt(self, torque: str, started: float, extra: dict, w0=None, t_min: float = 1.0,
                 lin: np.ndarray | None = None, refine=None, early=None):
        """One solve and its validation -> (Move or None, profile, info, w, LimitViolation or
        None). A velocity violation while the NLP has no velocity rows adds them and solves
        again, from the answer; other violations are returned for the caller's stage logic.
        refine (`solve_lazy_torque`'s) sees each move before the validator does; early (the
        same, or given alone) a move that the NLP planned to wait after, before its model
        round (`_refine_first`)."""
        rounds = 0
        while True:
            profile, info, w = self.solve(torque, w0, t_min, lin)
            info.update(extra)
            residual = residual_of(self.request, profile, self.tm)
            if rounds == 0 and early is not None:
                better = self._refine_first(profile, residual, info, early)
                if better is not None:
                    return better, profile, info, w, None
            # the model round first: a move solved again is never validated (the validator
            # was a fifth of a leg's time, and a third of its runs were on such moves)
            if rounds < MODEL_ROUNDS and self._correct_model(profile, residual, info):
                rounds += 1  # the exact arrival is off the bound: correct and re-solve
                extra = {**extra, "model_rounds": rounds}
                w0 = w
                continue
            if refine is not None:
                # the refinement first: when it gives a move (validated) that fires sooner, the
                # NLP's move is never validated (the fine LP's legs spent 4 ms on that)
                better = refine(self._unvalidated(profile, residual, info))
                if better is not None:
                    return better, profile, info, w, None
            try:
                move = finish(self.request, profile, self.backend.name, "optimal", started, info,
                              self.tm, residual=residual)
            except LimitViolation as exc:
                move, failure = None, exc
            else:
                return self.band_info(move), profile, info, w, None
            kinds = {v.kind for v in failure.report.violations}
            if "velocity" in kinds and not self.velocity:
                self.velocity = True
                extra = {**extra, "velocity_rows_added": True}
                w0 = w
                continue
            return None, profile, info, w, failure

    def exact_states(self, profile: Profile, residual: Arrival) -> np.ndarray:
        """(d, d') at arrival in every model (K, 6) under the model of record (cached per
        profile); the nominal one is `residual`'s, the profile's own arrival."""
        if self._states is None or self._states[0] is not profile:
            if self.models.count == 1:
                states = residual.state[None]
            else:
                states = arrival_states(self.models, self.request.robot, profile)
            self._states = (profile, states)
        return self._states[1]

    def _unvalidated(self, prof: Profile, residual: Arrival, info: dict) -> Move:
        """The NLP's move as refine sees it: not yet validated, its exact arrival known."""
        return Move(request=self.request, profile=prof, backend=self.backend.name,
                    status="optimal", residual=residual, solve_time_s=0.0, info=dict(info))

    def _refine_first(self, prof: Profile, residual: Arrival, info: dict, refine):
        """refine's move for the NLP's move `prof` before its model round, if the NLP
        planned to wait more than REFINE_FIRST_WAIT_S after it and that move fires no later
        than the NLP planned (T + its wait): the round would correct the NLP's model towards
        that plan and solve again, and the fine LP would then search from the new move
        (its move fired sooner than such a plan on 22 of 22 legs of the service bench's
        100-hole plan); or None."""
        planned_wait = info.get("wait_nlp_s", 0.0)
        if planned_wait <= REFINE_FIRST_WAIT_S or not self._model_off(prof, residual, info):
            return None
        better = refine(self._unvalidated(prof, residual, info))
        tol = self.request.options.settle_tolerance_m
        if better is None or (better.duration + better.settle_time(tol)
                              > prof.duration + planned_wait):
            return None
        return better

    def _model_off(self, prof: Profile, residual: Arrival, info: dict) -> bool:
        """Whether the NLP's move `prof` (its exact nominal arrival `residual`, its solve's
        `info`) arrives above the firing tolerance at the NLP's fire time in some model
        (model of record, `dynamics.propagation`), where a model round can correct it."""
        opt = self.request.options
        bound = opt.residual_fraction * opt.settle_tolerance_m
        wait = info.get("wait_nlp_s", 0.0)
        states = self.exact_states(prof, residual)
        # the bound sits below the firing tolerance: that margin absorbs small model errors
        if not math.isfinite(bound) or (
                worst_envelope(self.models, states, wait) <= opt.settle_tolerance_m):
            return False
        tip_nlp = info.get("residual_tip_nlp_m", 0.0)
        if tip_nlp > bound * (1 + SMOOTHING):
            return False  # the NLP could not meet the bound in its own model: no correction helps
        return prof.qdd.shape == (self.n + 1, 3)

    def _correct_model(self, prof: Profile, residual: Arrival, info: dict) -> bool:
        """If `_model_off`, take the NLP's modes from that move's path and move each model's
        correction by what is left between the NLP's arrival and the exact one; -> whether
        it did (then the caller solves again)."""
        if not self._model_off(prof, residual, info):
            return False
        self.correct_to(prof, prof.duration / self.t_ref, self.exact_states(prof, residual))
        return True

    def correct_to(self, prof: Profile, t_scaled: float, states: np.ndarray) -> None:
        """Take the NLP's modes along `prof` (a move on this problem's grid, of time T~
        `t_scaled`) and move each model's correction by what is left between that move's
        arrival in the NLP's model and `states` (K, 6), its exact arrivals in the K models
        (the model rounds; `fire_lp`'s, nominal only)."""
        a = prof.qdd[1:-1] * self.a_scale
        self.set_path(prof)
        for m in range(len(states)):
            model = self._arrival_z(t_scaled, a, m)
            tm, zeta, x = self.models.targets[m], self.models.zetas[m], states[m]
            p = tm.participation
            exact = ocp_modes.to_z(tm.omega, zeta, p @ x[:3], p @ x[3:])
            self.params[self._slices(m)[2]] += _pairs(exact - model) / self.z_ref

    def band_info(self, move: Move) -> Move:
        """A robust move with the wait until the worst of its models is below the tolerance
        (exact arrivals) in its info as band_wait_s [s]; other moves as they are."""
        if self.models.count == 1:
            return move
        wait = worst_wait(self.models, self.exact_states(move.profile, move.residual),
                          self.request.options.settle_tolerance_m)
        return replace(move, info={**move.info, "band_wait_s": wait,
                                   "band_models": self.models.count})

    def solve_lazy_torque(self, started: float, refine=None) -> Move:
        """Torque and joint range, lazily (each stage only when the validator asks for it):

        1. the small NLP without torque rows, unless ruckig's move (nearly) breaks a torque
           limit;
        2. the torque rows linearised (M(q) qdd + b(q, qd), CasADi dynamics) about the last
           iterate -- the small NLP's move, or ruckig slowed down to hold the torque --
           re-linearised about each answer, the margin widened by any excess, LINEAR_ROUNDS
           times at most;
        3. the exact NLP (CasADi dynamics at the knots and midpoints, lifted knot states,
           joint range), warm-started from the last answer, its margin widened after a torque
           violation (MARGIN_RETRIES times).

        Velocity rows likewise join any stage whose move the validator finds too fast.
        A nominal stage without an answer to start from starts from `initial_guess` at any
        move time from ruckig's: ruckig slowed down for the torque is only the torque rows'
        linearisation point. The OCP reshapes the move to use the torque better, and starting
        IPOPT at the slowed time (1.2-1.5x ruckig's, the optimum 1.0-1.25x) cost 100-150
        iterations on such moves (the service bench's 100-hole plan: 4202 iterations in all,
        2850 without; its fire times 0.54 s sooner over its 94 legs). A robust move starts at
        the slowed time, as before: bench/robust.py's robust plan fired 4.6 % above the
        tolerance that way and 5.3 % with the nominal start (the acceptance is 5 %).

        refine : callable(Move) -> Move or None, optional -- given the torque-free stage's
            moves before the validator sees them (unvalidated, their exact residual known),
            the torque-free and linear stages' moves before a model round (`_refine_first`)
            and the torque stages' validated move; a validated move it returns ends the solve
            (the OCP backend's fine LP, `fire_lp.fire_sooner`)
        """
        req = self.request
        lifted_kinds = {"torque", "position"}
        k = self.torque_scale()
        info0: dict = {}
        if not math.isfinite(k):  # gravity alone is near a limit on ruckig's path
            k = 1.0 + 1e-9  # torque rows from the start, no slowing down of the warm start
        w0, iterate = None, self.warm.time_scaled(max(k, 1.0))
        t_start = 1.0 if self.models.count == 1 else max(k, 1.0)  # of a stage's first start
        need_exact = False
        if k <= 1.0:
            # refined before validation here only: the validator refuses many of the torque
            # stages' moves, which the next round replaces (an LP search on them cost ~100 ms,
            # in vain, or gave a move later than the next round's), so theirs is refined once
            # validated
            move, profile, info, w0, exc = self._attempt("none", started, {}, refine=refine,
                                                         early=refine)
            if move is not None:
                return move
            kinds = {v.kind for v in exc.report.violations}
            if not kinds <= lifted_kinds:
                raise exc
            need_exact = "position" in kinds
            iterate, info0 = profile, {"iterations_without_torque": info["iterations"]}
        else:
            info0 = {"predicted_torque": True}
        margin = self.backend.torque_margin
        rounds = 0
        while not need_exact and rounds < LINEAR_ROUNDS:
            rounds += 1
            self.set_torque_margin(margin)
            try:
                move, profile, info, w0, exc = self._attempt(
                    "linear", started, {**info0, "torque_margin": margin, "linear_rounds": rounds},
                    w0, t_start, self.linearization(iterate), early=refine)
            except InfeasibleMotionError:
                break
            if move is not None:  # validated; or the fine LP's already (`_refine_first`)
                return move if move.status == "optimal_fine" else _refined(move, refine)
            found = exc.report.violations
            if not {v.kind for v in found} <= lifted_kinds:
                raise exc
            need_exact = any(v.kind == "position" for v in found)
            torque = [v.excess for v in found if v.kind == "torque"]
            if torque:
                margin = min(0.5, margin + max(torque) + 0.005)
            iterate = profile
        info0["linear_rounds"] = rounds
        if w0 is not None:
            a = w0[1 : 1 + 3 * (self.n - 1)].reshape(self.n - 1, 3)
            lay = get_model(req.robot, self.n, self.velocity, "exact", self.backend.ipopt,
                            self.models.count).lay
            w0 = self.assemble(lay, float(w0[0]), a)
        for attempt in range(MARGIN_RETRIES + 1):
            self.set_torque_margin(margin)
            extra = {**info0, "torque_margin": margin, "position_margin": self.position_margin}
            try:
                move, profile, info, w, exc = self._attempt("exact", started, extra, w0,
                                                            t_start)
            except InfeasibleMotionError:
                if w0 is None:
                    raise
                # IPOPT failed from the last answer: start again from ruckig
                move, profile, info, w, exc = self._attempt(
                    "exact", started, {**extra, "restarted_from_ruckig": True}, None, t_start)
            if move is not None:
                return _refined(move, refine)
            found = exc.report.violations
            if not {v.kind for v in found} <= lifted_kinds or attempt == MARGIN_RETRIES:
                raise exc
            torque = [v.excess for v in found if v.kind == "torque"]
            if torque:
                margin = min(0.5, margin + max(torque) + 0.01)
            over = [abs(v.value - v.limit) for v in found if v.kind == "position"]
            if over:
                self.position_margin += max(over) + 1e-3
            w0 = w
        raise AssertionError("unreachable")  # pragma: no cover

    def linearization(self, profile: Profile) -> np.ndarray:
        """Parameters of the linearised torque rows about `profile`: at each of
        `ocp_model.torque_points` (as fractions of its duration) M(q) row-major and
        b = H(q, qd) + G(q), from the CasADi dynamics; shape (12 (2N - 1),)."""
        frac = ocp_model.torque_points(self.n)
        q, qd, _, _ = profile.evaluate(frac * profile.duration)
        dyn = casadi_dynamics(self.request.robot)
        m = len(frac)
        mass = dyn.mass_matrix.map(m)(q.T).full()  # (3, 3 m): blocks side by side
        mass = mass.reshape(3, m, 3).transpose(1, 0, 2)  # (m, 3, 3)
        zero = np.zeros_like(q)
        b = mapped_torque_gravity(self.request.robot, m)(q.T, qd.T, zero.T)[0].full().T  # H + G
        return np.concatenate([mass.reshape(m, 9), b], axis=1).T.ravel(order="F")

    def set_torque_margin(self, margin: float) -> None:
        """Enforce the torque limits this far (relative) below the limits at the NLP's nodes."""
        sl = ocp_model.param_slices()["tau_max"]
        self.params[sl] = self.request.limits.torque * (1.0 - margin)


def _unit_responses(n: int, h: float) -> np.ndarray:
    """Final (q, qd, qdd) of one joint from rest after unit jerk in interval k: (3, n)."""
    steps = (n - 1 - np.arange(n)) * h  # time left after interval k
    q = h**3 / 6 + h**2 / 2 * steps + h * steps**2 / 2
    qd = h**2 / 2 + h * steps
    qdd = np.full(n, h)
    return np.stack([q, qd, qdd])


def project_terminal(jerk: np.ndarray, h: float, distance: np.ndarray) -> np.ndarray:
    """The least change of jerk (n, 3) [rad/s^3] that makes the move from rest arrive exactly at
    rest after `distance` (3,) [rad] with intervals of h [s]."""
    n = jerk.shape[0]
    c = _unit_responses(n, h)  # (3, n)
    target = np.stack([distance, np.zeros(3), np.zeros(3)])  # (3 quantities, 3 joints)
    miss = target - c @ jerk
    # minimum-norm correction, row-scaled so the three equations are comparable
    scale = np.array([1.0, h, h * h])[:, None]
    cs = c / scale
    corr = cs.T @ np.linalg.solve(cs @ cs.T, miss / scale)
    return jerk + corr


def integrate(q0: np.ndarray, jerk: np.ndarray, h: float) -> Profile:
    """Profile from rest at q0 (3,) [rad] with jerk (n, 3) [rad/s^3] on intervals of h [s].

    Knot by knot, qdd_{k+1} = qdd_k + h j_k, qd_{k+1} = qd_k + h (qdd_k + h j_k / 2) and
    q_{k+1} = q_k + h (qd_k + h (qdd_k / 2 + h j_k / 6)): three running sums (the fine LP's
    48-interval moves made a Python loop over the knots 5 % of a plan's time)."""
    n = jerk.shape[0]
    zero = np.zeros((1, 3))
    qdd = np.concatenate([zero, np.cumsum(h * jerk, axis=0)])
    qd = np.concatenate([zero, np.cumsum(h * (qdd[:-1] + h * jerk / 2), axis=0)])
    q = np.asarray(q0, dtype=float) + np.concatenate(
        [zero, np.cumsum(h * (qd[:-1] + h * (qdd[:-1] / 2 + h * jerk / 6)), axis=0)])
    return Profile(np.arange(n + 1) * h, q, qd, qdd, jerk.copy())
