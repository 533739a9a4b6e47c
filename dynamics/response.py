"""Forced response of the flexible joints, exact by modal superposition (Eq. 13-15).

Riveting (at a fixed pose q): M d'' + C d' + K d = J^T e F(t), C modal with ratio zeta. In
mass-normalised modal coordinates every mode is a unit-mass damped oscillator
    eta_i'' + 2 zeta w_i eta_i' + w_i^2 eta_i = b_i f(t),  b_i = phi_i^T J^T e F0,
driven by the unit half-sine train f(t). Each blow adds the same single-pulse response and
between blows the oscillators ring freely, so the state before every blow follows from a
short recursion and the response at any time is closed form. Peaks are found on a grid fine
against the highest mode and then refined by Newton's method on the exact derivatives, so
they are exact to rounding (checked against RK45 in the tests and bench/response.py).

Motion (MODEL.md): M d'' + C d' + K d = -M qdd(t) about the target pose; `motion_response`
integrates it exactly for a piecewise-linear qdd (what a jerk-limited move is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from dynamics.impact import Gun
from dynamics.kinematics import _as_poses, jacobian
from dynamics.modal import Modes, generalized_modes, modal_analysis
from dynamics.rigid_body import mass_matrix
from dynamics.robot import RobotModel

SAMPLES_PER_PERIOD = 16  # coarse grid against the highest mode, before Newton refinement
NEWTON_STEPS = 4
CHUNK = 512  # poses per vectorised block (bounds memory at ~ CHUNK * 6 * samples floats)


def free_vibration(x0, v0, omega, sigma, omega_d, tau):
    """State of unit-mass damped oscillators after ringing freely for tau.

    All arguments broadcast; x0 [m or rad], v0 [per s], omega, sigma = zeta omega, omega_d
    [rad/s], tau [s] -> (x, v) of the broadcast shape.
    """
    decay = np.exp(-sigma * tau)
    c, s = np.cos(omega_d * tau), np.sin(omega_d * tau)
    x = decay * (x0 * c + (v0 + sigma * x0) / omega_d * s)
    v = decay * (v0 * c - (omega**2 * x0 + sigma * v0) / omega_d * s)
    return x, v


class BlowTrain:
    """Unit-mass modal oscillators driven by the gun's unit half-sine blow train.

    omega : ndarray, shape (n, p), [rad/s] -- modal frequencies of n poses, p modes
    zeta : float -- modal damping ratio in [0, 1)
    gun : Gun -- blow rate, count and pulse width (its force is applied by the caller)
    """

    def __init__(self, omega: np.ndarray, zeta: float, gun: Gun):
        self.gun = gun
        self.omega = np.asarray(omega, dtype=float)
        self.sigma = zeta * self.omega
        self.omega_d = self.omega * math.sqrt(1.0 - zeta**2)
        big_omega = math.pi / gun.pulse_width_s
        detune = self.omega**2 - big_omega**2
        if zeta == 0.0:
            # Pulse frequency on a natural frequency with no damping: the closed form is 0/0.
            # Detune by 1e-7 relative; the response is continuous there.
            tiny = np.abs(detune) < 1e-7 * big_omega**2
            detune = np.where(tiny, 1e-7 * big_omega**2, detune)
        den = detune**2 + (2 * self.sigma * big_omega) ** 2
        self.pulse_a = detune / den  # particular solution A sin(W t) + B cos(W t)
        self.pulse_b = -2 * self.sigma * big_omega / den
        self.big_omega = big_omega
        w, period = gun.pulse_width_s, gun.period_s
        end_x, end_v = self._pulse(np.full_like(self.omega, w))
        self.pulse_end = (end_x, end_v)
        # one blow's contribution to the state one period after it starts
        gx, gv = self._free(end_x, end_v, period - w)
        sx = np.zeros((gun.blows,) + self.omega.shape)
        sv = np.zeros_like(sx)
        for k in range(1, gun.blows):
            fx, fv = self._free(sx[k - 1], sv[k - 1], period)
            sx[k], sv[k] = fx + gx, fv + gv
        self.start_x, self.start_v = sx, sv  # state just before blow k, shape (N, n, p)

    def _free(self, x0, v0, tau):
        return free_vibration(x0, v0, self.omega, self.sigma, self.omega_d, tau)

    def _pulse(self, tau):
        """Response to one unit pulse from rest, valid for 0 <= tau <= w."""
        a, b = self.pulse_a, self.pulse_b
        wt = self.big_omega * tau
        hx, hv = self._free(-b, -a * self.big_omega, tau)
        return (
            a * np.sin(wt) + b * np.cos(wt) + hx,
            self.big_omega * (a * np.cos(wt) - b * np.sin(wt)) + hv,
        )

    def state(self, t: np.ndarray, idx: np.ndarray | None = None):
        """Exact modal (eta, eta', eta'') at times t.

        t : ndarray, shape (n, m) for all poses, or shape (c,) with idx (c,) naming the pose of
            each time; [s], t >= 0 -> three arrays of shape t.shape + (p,).
        """
        gun = self.gun
        t = np.asarray(t, dtype=float)
        k = np.clip(np.floor(t * gun.frequency_hz), 0, gun.blows - 1).astype(int)
        tau = (t - k * gun.period_s)[..., None]
        names = (
            self.omega,
            self.sigma,
            self.omega_d,
            self.pulse_a,
            self.pulse_b,
            self.pulse_end[0],
            self.pulse_end[1],
        )
        if idx is None:  # t (n, m): every pose at its own m times
            rows = np.arange(self.omega.shape[0])[:, None]
            om, sig, od, pa, pb, ex, ev = (a[:, None, :] for a in names)
        else:  # t (c,), pose idx (c,)
            rows = idx
            om, sig, od, pa, pb, ex, ev = (a[idx] for a in names)
        sx, sv = self.start_x[k, rows], self.start_v[k, rows]
        x, v = free_vibration(sx, sv, om, sig, od, tau)
        w = gun.pulse_width_s
        on = tau < w
        tin = np.minimum(tau, w)
        wt = self.big_omega * tin
        hx, hv = free_vibration(-pb, -pa * self.big_omega, om, sig, od, tin)
        in_x = pa * np.sin(wt) + pb * np.cos(wt) + hx
        in_v = self.big_omega * (pa * np.cos(wt) - pb * np.sin(wt)) + hv
        out_x, out_v = free_vibration(ex, ev, om, sig, od, np.maximum(tau - w, 0.0))
        x = x + np.where(on, in_x, out_x)
        v = v + np.where(on, in_v, out_v)
        force = np.where(on, np.sin(self.big_omega * tin), 0.0)
        a = force - 2 * sig * v - om**2 * x
        return x, v, a

    def sampled(self, samples_per_blow: int) -> tuple[np.ndarray, np.ndarray]:
        """eta on the uniform grid t_j = j T / K over [0, N T]: (t shape (S,), eta (n, p, S))."""
        gun, kk = self.gun, samples_per_blow
        tau = np.arange(kk) * (gun.period_s / kk)
        om, sig, od = (a[:, :, None] for a in (self.omega, self.sigma, self.omega_d))
        decay = np.exp(-sig * tau)
        cos_b, sin_b = decay * np.cos(od * tau), decay * np.sin(od * tau)
        w = gun.pulse_width_s
        on = tau < w
        tin = np.minimum(tau, w)
        pa, pb = self.pulse_a[:, :, None], self.pulse_b[:, :, None]
        hx, _ = free_vibration(-pb, -pa * self.big_omega, om, sig, od, tin)
        in_x = pa * np.sin(self.big_omega * tin) + pb * np.cos(self.big_omega * tin) + hx
        out_x, _ = free_vibration(
            self.pulse_end[0][:, :, None],
            self.pulse_end[1][:, :, None],
            om,
            sig,
            od,
            np.maximum(tau - w, 0.0),
        )
        pulse = np.where(on, in_x, out_x)  # (n, p, K)
        sx = np.moveaxis(self.start_x, 0, -1)[..., None]  # (n, p, N, 1)
        sv = np.moveaxis(self.start_v, 0, -1)[..., None]
        coef_s = (sv + sig[..., None] * sx) / od[..., None]
        f32 = np.float32  # the coarse grid only locates peaks; Newton refines them in float64
        eta = (
            sx.astype(f32) * cos_b[:, :, None, :].astype(f32)
            + coef_s.astype(f32) * sin_b[:, :, None, :].astype(f32)
            + pulse[:, :, None, :].astype(f32)
        )
        eta = eta.reshape(eta.shape[0], eta.shape[1], -1)
        t_end = np.array([gun.duration_s])
        x_end, _, _ = self.state(np.broadcast_to(t_end, (self.omega.shape[0], 1)))
        eta = np.concatenate([eta, np.moveaxis(x_end, 1, 2).astype(f32)], axis=-1)
        t = np.concatenate([np.arange(gun.blows * kk) * (gun.period_s / kk), t_end])
        return t, eta


@dataclass(frozen=True)
class ImpactResponse:
    """Peak response to one rivet's blow train at each of n poses.

    peak_deflection : ndarray, shape (n, 3), [rad] -- max |delta_j| over [0, N/f]
    peak_tip_deflection : ndarray, shape (n,), [m] -- max |J delta| over [0, N/f]
    natural_frequencies_hz : ndarray, shape (n, 3), [Hz]
    """

    peak_deflection: np.ndarray
    peak_tip_deflection: np.ndarray
    natural_frequencies_hz: np.ndarray


def _outputs(robot: RobotModel, q, modes: Modes, direction, force_n: float) -> np.ndarray:
    """Output matrices mapping modal coordinates to (delta_1..3, tip x, y, z): (n, 6, 3)."""
    jac = jacobian(robot, q)
    b = np.einsum("nji,nj->ni", jac @ modes.shapes, direction) * force_n  # phi_i^T J^T e F0
    y_joint = modes.shapes * b[:, None, :]
    return np.concatenate([y_joint, jac @ y_joint], axis=1)


def peaks(train: BlowTrain, outputs: np.ndarray, samples_per_blow: int) -> np.ndarray:
    """Peak |delta_j| (3) and |tip| (1) over the window, exact to rounding.

    train : BlowTrain of n poses
    outputs : ndarray, shape (n, r, 6, p) -- r sets of output rows per pose, each mapping the
        modal coordinates to (delta_1..3 [rad], tip x, y, z [m]) (r > 1 when several load
        cases share one pose's modes, e.g. the gun at several joint-1 angles)
    -> ndarray, shape (n, r, 4)
    """
    t, eta = train.sampled(samples_per_blow)
    y = outputs.astype(np.float32) @ eta[:, None]  # (n, r, 6, S)
    mags = np.concatenate(
        [np.abs(y[..., :3, :]), np.linalg.norm(y[..., 3:, :], axis=-2)[..., None, :]], axis=-2
    )
    best = mags.max(axis=-1)  # (n, r, 4)
    # Every sampled local max close enough to the best may hide the true peak: refine them all.
    dt = t[1] - t[0]
    per_mode = float(train.omega.max()) / (2 * math.pi) * dt
    slack = 3.0 * (1 - math.cos(math.pi * min(per_mode, 0.5)))
    left = np.concatenate(
        [np.full(mags.shape[:-1] + (1,), -np.inf, np.float32), mags[..., :-1]], -1
    )
    right = np.concatenate(
        [mags[..., 1:], np.full(mags.shape[:-1] + (1,), -np.inf, np.float32)], -1
    )
    local = (mags >= left) & (mags >= right) & (mags >= (1 - slack) * best[..., None])
    pose, case, qty, ti = np.nonzero(local)
    lo = np.maximum(t[ti] - dt, 0.0)
    hi = np.minimum(t[ti] + dt, t[-1])
    rows = _quantity_rows(outputs[pose, case], qty)  # (c, 3 comps, p)

    def objective(tt):
        x, v, a = train.state(tt, pose)
        yy = np.einsum("ckp,cp->ck", rows, x)
        yd = np.einsum("ckp,cp->ck", rows, v)
        ydd = np.einsum("ckp,cp->ck", rows, a)
        return (yy**2).sum(-1), 2 * (yy * yd).sum(-1), 2 * ((yd**2) + yy * ydd).sum(-1)

    tt = t[ti]
    f0, g, h = objective(tt)
    for step_no in range(NEWTON_STEPS):
        if step_no:
            _, g, h = objective(tt)
        step = np.where(h < 0, -g / np.where(h < 0, h, -1.0), 0.0)
        tt = np.clip(tt + step, lo, hi)
    f1, _, _ = objective(tt)
    out = np.zeros(best.shape)
    np.maximum.at(out, (pose, case, qty), np.sqrt(np.maximum(f0, f1)))
    return out


def _quantity_rows(outputs: np.ndarray, qty: np.ndarray) -> np.ndarray:
    """For each candidate the output rows whose Euclidean norm is the quantity: (c, 3, p).

    Joint j -> row j padded with two zero rows; tip -> rows 3..5.
    """
    c, _, p = outputs.shape
    rows = np.zeros((c, 3, p))
    joint = qty < 3
    rows[joint, 0] = outputs[joint, qty[joint]]
    rows[~joint] = outputs[~joint, 3:6]
    return rows


def samples_per_blow(gun: Gun, omega_max: float) -> int:
    """Coarse-grid samples per blow period: SAMPLES_PER_PERIOD per period of the top mode."""
    f_top = omega_max / (2 * math.pi)
    return max(8, int(math.ceil(SAMPLES_PER_PERIOD * f_top / gun.frequency_hz)))


def impact_response(robot: RobotModel, q, gun: Gun | None = None, direction=None) -> ImpactResponse:
    """Peak response to one rivet's blow train, batched over poses.

    q : ndarray, shape (n, 3) or (3,), [rad]
    gun : Gun (default: MODEL.md's); its damping ratio is the modal damping
    direction : ndarray, shape (3,) or (n, 3) -- unit push direction in the base frame;
        default gun.push_direction()
    """
    gun = gun or Gun()
    q = np.atleast_2d(_as_poses(q))
    e = gun.push_direction() if direction is None else np.asarray(direction, dtype=float)
    e = np.broadcast_to(e, q.shape)
    modes = modal_analysis(robot, q)
    # Poses sorted by their top frequency share a coarse grid fitted to that frequency.
    order = np.argsort(modes.omega[:, -1], kind="stable")
    result = np.empty((q.shape[0], 4))
    for lo in range(0, q.shape[0], CHUNK):
        sl = order[lo : lo + CHUNK]
        sub = Modes(modes.omega[sl], modes.shapes[sl])
        train = BlowTrain(sub.omega, gun.damping_ratio, gun)
        outputs = _outputs(robot, q[sl], sub, e[sl], gun.force_n)
        result[sl] = peaks(train, outputs[:, None], samples_per_blow(gun, float(sub.omega.max())))[
            :, 0
        ]
    freqs = modes.frequencies_hz
    return ImpactResponse(
        peak_deflection=result[:, :3],
        peak_tip_deflection=result[:, 3],
        natural_frequencies_hz=freqs,
    )


def impact_deflection(robot: RobotModel, q, t, gun: Gun | None = None, direction=None):
    """Joint deflection delta(t) while riveting at one pose, exact.

    q : ndarray, shape (3,), [rad]; t : ndarray, shape (m,), [s] from the first blow
    -> (delta shape (m, 3) [rad], delta' shape (m, 3) [rad/s], tip shape (m, 3) [m])
    """
    gun = gun or Gun()
    q = np.atleast_2d(_as_poses(q))
    e = np.atleast_2d(gun.push_direction() if direction is None else direction)
    modes = modal_analysis(robot, q)
    train = BlowTrain(modes.omega, gun.damping_ratio, gun)
    out = _outputs(robot, q, modes, e, gun.force_n)[0]
    x, v, _ = train.state(np.asarray(t, dtype=float)[None, :])
    return x[0] @ out[:3].T, v[0] @ out[:3].T, x[0] @ out[3:].T


def impact_end_state(robot: RobotModel, q, gun: Gun, direction) -> tuple[np.ndarray, np.ndarray]:
    """Joint deflection and its rate when a rivet's response window ends, batched.

    q : ndarray, shape (n, 3), [rad]; direction : ndarray, shape (n, 3) or (3,)
    -> delta (n, 3) [rad], delta_dot (n, 3) [rad/s] at t = N/f
    """
    q = np.atleast_2d(_as_poses(q))
    e = np.broadcast_to(np.asarray(direction, dtype=float), q.shape)
    modes = modal_analysis(robot, q)
    train = BlowTrain(modes.omega, gun.damping_ratio, gun)
    out = _outputs(robot, q, modes, e, gun.force_n)
    x, v, _ = train.state(np.full((q.shape[0], 1), gun.duration_s))
    return (np.einsum("njp,np->nj", out[:, :3], x[:, 0]),
            np.einsum("njp,np->nj", out[:, :3], v[:, 0]))


# -- motion-induced vibration ------------------------------------------------------------------


@dataclass(frozen=True)
class MotionResponse:
    """Residual vibration of a move at arrival (modes at the target pose).

    eta, eta_dot : ndarray, shape (3,) -- modal state at the end of the move
    energy : float, [J] -- residual modal energy 1/2 sum(eta'^2 + w^2 eta^2)
    tip_amplitude : float, [m] -- envelope of the free tip vibration at arrival,
        sum_i |J phi_i| a_i (an upper bound on every later tip excursion)
    tip_deflection : float, [m] -- |J Phi eta| at arrival
    omega : ndarray, shape (3,), [rad/s]; zeta : float
    mode_tip : ndarray, shape (3,), [m per unit modal amplitude] -- |J phi_i|
    amplitudes : ndarray, shape (3,) -- modal amplitudes a_i
    """

    eta: np.ndarray
    eta_dot: np.ndarray
    energy: float
    tip_amplitude: float
    tip_deflection: float
    omega: np.ndarray
    zeta: float
    mode_tip: np.ndarray
    amplitudes: np.ndarray

    def envelope(self, tau) -> np.ndarray:
        """Tip-vibration envelope tau [s] after arrival, shape of tau, [m]."""
        tau = np.asarray(tau, dtype=float)[..., None]
        return (self.mode_tip * self.amplitudes * np.exp(-self.zeta * self.omega * tau)).sum(-1)

    def settle_time(self, tolerance_m: float) -> float:
        """Time after arrival [s] until the tip envelope stays below tolerance_m (inf if never)."""
        if self.tip_amplitude <= tolerance_m:
            return 0.0
        if self.zeta == 0.0:
            return math.inf
        hi = 1e-3
        while self.envelope(hi) > tolerance_m:
            hi *= 2.0
        lo = hi / 2.0 if hi > 1e-3 else 0.0
        for _ in range(60):  # bisection on a decreasing function
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.envelope(mid) > tolerance_m else (lo, mid)
        return hi


@dataclass(frozen=True)
class TargetModes:
    """What the motion response needs of the target pose (compute once per move).

    omega : (3,) [rad/s]; shapes : (3, 3); mass : (3, 3) [kg m^2]; jacobian : (3, 3) [m/rad]
    """

    omega: np.ndarray
    shapes: np.ndarray
    mass: np.ndarray
    jacobian: np.ndarray

    @property
    def participation(self) -> np.ndarray:
        """Phi^T M, shape (3, 3): modal forcing is -participation @ qdd."""
        return self.shapes.T @ self.mass

    @property
    def mode_tip(self) -> np.ndarray:
        """|J phi_i|, shape (3,), [m]."""
        return np.linalg.norm(self.jacobian @ self.shapes, axis=0)


def target_modes(robot: RobotModel, q_target) -> TargetModes:
    """Modes, mass matrix and Jacobian at one target pose q_target, shape (3,), [rad]."""
    return target_modes_batch(robot, np.asarray(q_target, dtype=float).reshape(1, 3))[0]


def target_modes_batch(robot: RobotModel, q) -> tuple[TargetModes, ...]:
    """`target_modes` of every pose of q, shape (n, 3), [rad], in one batched pass."""
    q = np.atleast_2d(_as_poses(q))
    mass = mass_matrix(robot, q)
    modes = generalized_modes(mass, robot.stiffness)
    jac = jacobian(robot, q)
    return tuple(
        TargetModes(modes.omega[i], modes.shapes[i], mass[i], jac[i]) for i in range(q.shape[0])
    )


def _segment_terms(lam, h, u0, u1):
    """Exact integral of e^{-lam r} (u0 + (u1 - u0) r / h) over r in [0, h] (first-order hold)."""
    lh = lam * h
    small = np.abs(lh) < 1e-4
    e = np.exp(-lh)
    i0 = np.where(small, h * (1 - lh / 2 + lh**2 / 6), (1 - e) / np.where(small, 1, lam))
    i1 = np.where(
        small,
        h**2 * (0.5 - lh / 3 + lh**2 / 8),
        (1 - e * (1 + lh)) / np.where(small, 1, lam) ** 2,
    )
    return u0 * i0 + (u1 - u0) / h * i1


def motion_modal_history(tm: TargetModes, zeta: float, t, qdd):
    """Modal state (eta, eta') at every sample of a move, exact for piecewise-linear qdd.

    t : ndarray, shape (m,), [s], increasing; qdd : ndarray, shape (m, 3), [rad/s^2]
    -> eta, eta_dot : ndarray, shape (m, 3)
    """
    t = np.asarray(t, dtype=float)
    qdd = np.asarray(qdd, dtype=float)
    u = -(qdd @ tm.participation.T)  # (m, p) modal forcing
    sigma = zeta * tm.omega
    wd = tm.omega * math.sqrt(1 - zeta**2)
    lam = -sigma + 1j * wd  # eta = Im(z) / wd, eta' = Im(lam z) / wd, z' = lam z + u
    h = np.diff(t)[:, None]
    if h.size == 0:
        zero = np.zeros((t.size, 3))
        return zero, zero.copy()
    seg = np.exp(lam * h) * _segment_terms(lam, h, u[:-1], u[1:])  # (m-1, p)
    if np.allclose(h, h[0], rtol=1e-9, atol=0):
        a = np.exp(lam * h[0, 0])
        z = np.stack(
            [lfilter([1.0], [1.0, -a[i]], np.concatenate([[0], seg[:, i]])) for i in range(3)],
            axis=1,
        )
    else:
        z = np.zeros((t.size, 3), dtype=complex)
        step = np.exp(lam * h)
        for k in range(t.size - 1):
            z[k + 1] = step[k] * z[k] + seg[k]
    return z.imag / wd, (lam * z).imag / wd


def motion_response(tm: TargetModes, zeta: float, t, qdd) -> MotionResponse:
    """Residual vibration at the end of a move sampled at t with accelerations qdd.

    t : ndarray, shape (m,), [s]; qdd : ndarray, shape (m, 3), [rad/s^2], piecewise linear
    between samples (exact then; jerk-limited moves are).
    """
    t = np.asarray(t, dtype=float)
    qdd = np.asarray(qdd, dtype=float)
    u = -(qdd @ tm.participation.T)
    sigma = zeta * tm.omega
    wd = tm.omega * math.sqrt(1 - zeta**2)
    lam = -sigma + 1j * wd
    if t.size < 2:
        z = np.zeros(3, dtype=complex)
    else:
        h = np.diff(t)[:, None]
        seg = _segment_terms(lam, h, u[:-1], u[1:]) * np.exp(lam * (t[-1] - t[:-1, None]))
        z = seg.sum(axis=0)
    eta, eta_dot = z.imag / wd, (lam * z).imag / wd
    return residual_from_state(tm, zeta, eta, eta_dot)


def residual_from_state(tm: TargetModes, zeta: float, eta, eta_dot) -> MotionResponse:
    """MotionResponse from a modal state (eta, eta_dot), each shape (3,)."""
    sigma = zeta * tm.omega
    wd = tm.omega * math.sqrt(1 - zeta**2)
    amp = np.sqrt(eta**2 + ((eta_dot + sigma * eta) / wd) ** 2)
    tip = tm.jacobian @ tm.shapes @ eta
    return MotionResponse(
        eta=eta,
        eta_dot=eta_dot,
        energy=float(0.5 * np.sum(eta_dot**2 + tm.omega**2 * eta**2)),
        tip_amplitude=float(np.sum(tm.mode_tip * amp)),
        tip_deflection=float(np.linalg.norm(tip)),
        omega=tm.omega,
        zeta=zeta,
        mode_tip=tm.mode_tip,
        amplitudes=amp,
    )
