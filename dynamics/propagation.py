"""The joints' deflection along a motion, with the modes of the pose the arm is at.

The model of record (MODEL.md, "Motion-induced vibration"):

    M(q(t)) d'' + C(q(t)) d' + K d = -M(q(t)) qdd(t)        (F = 0 while moving)

is linear in the deflection d but its matrices follow the pose. Piecewise-frozen propagation
cuts the motion into short pieces, freezes M, C and the modes at each piece's mid-time pose,
propagates the state exactly there (each mode a damped oscillator driven by a linear forcing:
the acceleration of a jerk-limited move is piecewise linear), and maps the state from one
piece's modes to the next through (d, d'), which are continuous. As the pieces shrink this
converges to the model of record (tests: against scipy's integration of it, `dynamics.reference`).

How fine: a piece may turn no joint by more than `DQ_PIECE_RAD` and last no longer than
`MAX_PIECE_S`; a 0.2 s move of small joint travel is then some 40 pieces, an elbow flip
hundreds. Both numbers were chosen by measurement (bench/propagation.py, tests/dynamics).

The state everywhere is x = (d, d'), shape (..., 6), [rad, rad/s], joint coordinates: it means
the same thing in every piece, which is what lets a plan carry it from segment to segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dynamics.kinematics import _as_poses
from dynamics.modal import generalized_modes
from dynamics.response import TargetModes
from dynamics.rigid_body import mass_and_jacobian
from dynamics.robot import RobotModel

DQ_PIECE_RAD = 0.01  # [rad] largest joint turn in one frozen piece (bench/propagation.py)
# [s] longest frozen piece: the error grows with a piece's length even where the joints hardly
# turn (a 16-interval OCP move's 12 ms knot intervals left 2.4 % of the tolerance at the first
# blow against scipy, 9 % on a robust move's band model; 5 ms left 0.03 % and 0.01 %)
MAX_PIECE_S = 0.005
MAX_PIECES_PER_INTERVAL = 400  # a cap: no knot interval is cut finer than this


def pose_modes(robot: RobotModel, q, stiffness=None) -> TargetModes:
    """TargetModes at poses q, shape (n, 3), [rad]; `stiffness` (3,) [N m/rad] overrides the
    robot's (a model drawn from an uncertainty band)."""
    q = np.atleast_2d(_as_poses(q))
    mass, jac = mass_and_jacobian(robot, q)
    k = robot.stiffness if stiffness is None else np.asarray(stiffness, dtype=float)
    modes = generalized_modes(mass, k)
    return TargetModes(modes.omega, modes.shapes, mass, jac)


def _segment_moments(lam, h):
    """(int_0^h e^{-lam r} dr, int_0^h e^{-lam r} r dr), elementwise (complex lam)."""
    lh = lam * h
    small = np.abs(lh) < 1e-4
    safe = np.where(small, 1.0, lam)
    e = np.exp(-lh)
    i0 = np.where(small, h * (1 - lh / 2 + lh**2 / 6), (1 - e) / safe)
    i1 = np.where(small, h**2 * (0.5 - lh / 3 + lh**2 / 8), (1 - e * (1 + lh)) / safe**2)
    return i0, i1


def _segment_integral(moments, h, u0, u1):
    """int_0^h e^{-lam r} (u0 + (u1 - u0) r / h) dr, elementwise, from `_segment_moments`."""
    i0, i1 = moments
    return u0 * i0 + (u1 - u0) / h * i1


@dataclass(frozen=True)
class PieceTransitions:
    """x_{k+1} = A_k x_k + B_k qdd_k + C_k qdd_{k+1} over m pieces, x = (d, d') (6,).

    a : (m, 6, 6); b, c : (m, 6, 3)
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray


def piece_transitions(modes: TargetModes, zeta: float, h) -> PieceTransitions:
    """Exact transitions of each frozen piece (its modes, length h (m,) [s], linear qdd)."""
    h = np.asarray(h, dtype=float)[:, None]  # (m, 1)
    om = modes.omega
    sig = zeta * om
    wd = om * math.sqrt(1.0 - zeta**2)
    lam = -sig + 1j * wd
    phi, part = modes.shapes, modes.participation  # (m, 3, 3)
    decay = np.exp(-sig * h)
    c_, s_ = np.cos(wd * h), np.sin(wd * h)
    # free response of each mode in (eta, eta')
    fxx = decay * (c_ + sig * s_ / wd)
    fxv = decay * s_ / wd
    fvx = -decay * s_ * om**2 / wd
    fvv = decay * (c_ - sig * s_ / wd)
    m = h.shape[0]
    a = np.empty((m, 6, 6))
    # d1 = Phi (fxx * P d0 + fxv * P d0'), d1' = Phi (fvx * P d0 + fvv * P d0')
    a[:, :3, :3] = phi @ (fxx[:, :, None] * part)
    a[:, :3, 3:] = phi @ (fxv[:, :, None] * part)
    a[:, 3:, :3] = phi @ (fvx[:, :, None] * part)
    a[:, 3:, 3:] = phi @ (fvv[:, :, None] * part)
    # forced response from zero: z' = lam z + u, u = -P qdd (linear), eta = Im z / wd,
    # eta' = Im(lam z) / wd; per unit qdd_k (weight 1 - r/h) and qdd_{k+1} (weight r/h)
    e_lh = np.exp(lam * h)
    moments = _segment_moments(lam, h)  # shared by both weights
    w0 = e_lh * _segment_integral(moments, h, 1.0, 0.0)  # (m, 3) complex
    w1 = e_lh * _segment_integral(moments, h, 0.0, 1.0)
    b = np.empty((m, 6, 3))
    c = np.empty((m, 6, 3))
    for w, out in ((w0, b), (w1, c)):
        eta = (w.imag / wd)[:, :, None] * (-part)
        eta_d = ((lam * w).imag / wd)[:, :, None] * (-part)
        out[:, :3] = phi @ eta
        out[:, 3:] = phi @ eta_d
    return PieceTransitions(a, b, c)


def refine_knots(knots, q_at_knots, dq_piece: float = DQ_PIECE_RAD,
                 max_piece_s: float = MAX_PIECE_S) -> np.ndarray:
    """The pieces' boundaries: every knot, each knot interval cut into equal pieces so that
    none lasts longer than max_piece_s [s] and no joint turns by more than dq_piece [rad]
    within one (the joints' travel between knots
    bounds it: every joint of a rest-to-rest jerk-limited move is monotone between knots up to
    its velocity's zero crossings, which only shorten the travel).

    knots : (K + 1,) [s]; q_at_knots : (K + 1, 3) [rad] -> (P + 1,) [s]
    """
    knots = np.asarray(knots, dtype=float)
    if knots.size < 2:
        return knots.copy()
    travel = np.abs(np.diff(np.asarray(q_at_knots, dtype=float), axis=0)).max(axis=1)
    cuts = np.clip(np.maximum(np.ceil(travel / dq_piece), np.ceil(np.diff(knots) / max_piece_s)),
                   1, MAX_PIECES_PER_INTERVAL).astype(int)
    parts = [knots[:-1, None] + np.diff(knots)[:, None] * (np.arange(c) / c)[None, :]
             for c in np.unique(cuts)]
    pieces = np.concatenate([p[cuts == c].ravel() for p, c in zip(parts, np.unique(cuts),
                                                                  strict=True)])
    return np.unique(np.r_[pieces, knots[-1]])


def propagate(transitions: PieceTransitions, qdd, x0) -> tuple[np.ndarray, np.ndarray]:
    """States at every piece boundary from x0 (6,), qdd at the boundaries (m + 1, 3)
    [rad/s^2] -> (states (m + 1, 6), the whole motion's free transition (6, 6): the final
    state from another start x0' is final + transition @ (x0' - x0))."""
    qdd = np.asarray(qdd, dtype=float)
    forced = (np.einsum("mij,mj->mi", transitions.b, qdd[:-1])
              + np.einsum("mij,mj->mi", transitions.c, qdd[1:]))
    out = np.empty((qdd.shape[0], 6))
    out[0] = x0
    a = transitions.a
    x = np.asarray(x0, dtype=float)
    for k in range(a.shape[0]):
        x = a[k] @ x + forced[k]
        out[k + 1] = x
    return out, ordered_product(a)


def ordered_product(a: np.ndarray) -> np.ndarray:
    """a[m-1] @ ... @ a[1] @ a[0] for a (m, 6, 6) (the identity for m = 0): neighbours
    multiplied pairwise, all pairs in one batched product, log2(m) rounds instead of m."""
    p = a[::-1]
    if p.shape[0] == 0:
        return np.eye(a.shape[-1])
    while p.shape[0] > 1:
        pairs = p[: p.shape[0] // 2 * 2]
        merged = pairs[0::2] @ pairs[1::2]
        p = np.concatenate([merged, p[pairs.shape[0] :]]) if p.shape[0] % 2 else merged
    return p[0]


@dataclass(frozen=True)
class MotionVibration:
    """The deflection along one motion under the model of record.

    t : (P + 1,) [s] piece boundaries; x : (P + 1, 6) [rad, rad/s] (d, d') there
    modes : TargetModes of the P pieces; qdd : (P + 1, 3) [rad/s^2] at the boundaries
    zeta : float; transition : (6, 6) -- the final state's dependence on the initial one
    """

    t: np.ndarray
    x: np.ndarray
    modes: TargetModes
    qdd: np.ndarray
    zeta: float
    transition: np.ndarray

    @property
    def final(self) -> np.ndarray:
        """(d, d') at the end, (6,)."""
        return self.x[-1]

    def at(self, t) -> np.ndarray:
        """(d, d') at times t (n,) [s] inside [t_0, t_P], each propagated from the start of its
        piece with that piece's modes (the same model as the boundaries) -> (n, 6)."""
        t = np.clip(np.asarray(t, dtype=float), self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        tau = t - self.t[k]
        h = self.t[k + 1] - self.t[k]
        sub = TargetModes(self.modes.omega[k], self.modes.shapes[k], self.modes.mass[k],
                        self.modes.jacobian[k])
        frac = np.where(h > 0, tau / np.where(h > 0, h, 1.0), 0.0)[:, None]
        qdd_t = self.qdd[k] + frac * (self.qdd[k + 1] - self.qdd[k])
        tr = piece_transitions(sub, self.zeta, np.maximum(tau, 1e-300))
        out = (np.einsum("nij,nj->ni", tr.a, self.x[k]) + np.einsum("nij,nj->ni", tr.b,
               self.qdd[k]) + np.einsum("nij,nj->ni", tr.c, qdd_t))
        return np.where((tau <= 0)[:, None], self.x[k], out)


def _pieces(robot: RobotModel, zeta: float, profile, dq_piece: float, max_piece_s: float,
            stiffness=None):
    """The frozen pieces of `profile`: (boundaries (P + 1,) [s], qdd there (P + 1, 3),
    the pieces' modes, their transitions), P >= 1."""
    knots = np.asarray(profile.knots, dtype=float)
    t = refine_knots(knots, profile.evaluate(knots)[0], dq_piece, max_piece_s)
    mid = 0.5 * (t[:-1] + t[1:])
    q, _, qdd, _ = profile.evaluate(np.r_[t, mid])  # one evaluation: boundaries, mid-times
    modes = pose_modes(robot, q[t.size :], stiffness)
    return t, qdd[: t.size], modes, piece_transitions(modes, zeta, np.diff(t))


def motion_vibration(robot: RobotModel, zeta: float, profile, x0=None,
                     dq_piece: float = DQ_PIECE_RAD, stiffness=None,
                     max_piece_s: float = MAX_PIECE_S) -> MotionVibration:
    """Propagate (d, d') along `profile` (knots, evaluate(t) -> q, qd, qdd, jerk; piecewise
    linear qdd between knots) from x0 (6,) (default at rest, no deflection)."""
    knots = np.asarray(profile.knots, dtype=float)
    x0 = np.zeros(6) if x0 is None else np.asarray(x0, dtype=float)
    if knots.size < 2 or knots[-1] <= knots[0]:
        q, _, qdd, _ = profile.evaluate(knots[:1])
        modes = pose_modes(robot, q, stiffness)
        return MotionVibration(knots[:1].copy(), x0[None, :].copy(), modes, qdd, zeta,
                               np.eye(6))
    t, qdd, modes, tr = _pieces(robot, zeta, profile, dq_piece, max_piece_s, stiffness)
    x, total = propagate(tr, qdd, x0)
    return MotionVibration(t, x, modes, qdd, zeta, total)


def free_transition(modes: TargetModes, zeta: float, tau) -> np.ndarray:
    """State transition of free vibration at one frozen pose (modes of one pose, n = 1) over
    times tau (k,) [s] -> (k, 6, 6)."""
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    rep = TargetModes(*(np.broadcast_to(a, (tau.size,) + a.shape[1:]) for a in
                      (modes.omega, modes.shapes, modes.mass, modes.jacobian)))
    return piece_transitions(rep, zeta, np.maximum(tau, 1e-300)).a


def modal_amplitudes(modes: TargetModes, zeta: float, x) -> np.ndarray:
    """Envelope amplitude of each mode, a_i^2 = eta_i^2 + ((eta_i' + zeta w_i eta_i) /
    w_di)^2, for states x (n, 6) in the modes of poses (n,) (or one pose) -> (n, 3)."""
    x = np.atleast_2d(x)
    part = modes.participation
    eta = np.einsum("...ij,...j->...i", part, x[:, :3])
    eta_d = np.einsum("...ij,...j->...i", part, x[:, 3:])
    sig = zeta * modes.omega
    wd = modes.omega * math.sqrt(1.0 - zeta**2)
    return np.sqrt(eta**2 + ((eta_d + sig * eta) / wd) ** 2)


def tip_envelope(modes: TargetModes, zeta: float, x) -> np.ndarray:
    """MODEL.md's residual tip amplitude sum_i |J phi_i| a_i of states x (n, 6), [m], (n,)."""
    return (modes.mode_tip * modal_amplitudes(modes, zeta, x)).sum(axis=-1)


def final_states_over_models(robot: RobotModel, zetas, stiffnesses, profile, x0s,
                             dq_piece: float = DQ_PIECE_RAD) -> np.ndarray:
    """`motion_vibration(...).final` of one motion under K models at once (the motion fixed):
    zetas (K,), stiffnesses (K, 3) [N m/rad], x0s (K, 6) -> (K, 6)."""
    zetas = np.asarray(zetas, dtype=float)
    stiffnesses = np.asarray(stiffnesses, dtype=float)
    x = np.array(x0s, dtype=float)
    knots = np.asarray(profile.knots, dtype=float)
    if knots.size < 2 or knots[-1] <= knots[0]:
        return x
    t = refine_knots(knots, profile.evaluate(knots)[0], dq_piece)
    qdd = profile.evaluate(t)[2]
    mid = 0.5 * (t[:-1] + t[1:])
    mass, jac = mass_and_jacobian(robot, profile.evaluate(mid)[0])
    trs = []
    for k_model, z in zip(stiffnesses, zetas, strict=True):
        m = generalized_modes(mass, k_model)
        trs.append(piece_transitions(TargetModes(m.omega, m.shapes, mass, jac), float(z),
                                     np.diff(t)))
    a = np.stack([tr.a for tr in trs], axis=1)  # (P, K, 6, 6)
    forced = np.stack([np.einsum("mij,mj->mi", tr.b, qdd[:-1])
                       + np.einsum("mij,mj->mi", tr.c, qdd[1:]) for tr in trs], axis=1)
    for p in range(a.shape[0]):
        x = np.einsum("kij,kj->ki", a[p], x) + forced[p]
    return x
