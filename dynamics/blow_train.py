"""The rivet gun's blow train acting on the arm's modes, exact and closed form.

Every mode is a unit-mass damped oscillator driven by the unit half-sine train f(t). Each blow
adds the same single-pulse response and between blows the oscillators ring freely, so the state
before every blow follows from a short recursion and the response at any time is closed form.
"""

from __future__ import annotations

import math

import numpy as np

from dynamics.errors import TooLargeError
from dynamics.impact import Gun

SAMPLES_PER_PERIOD = 16  # coarse grid against the highest mode, before Newton refinement
MAX_TRAIN_SAMPLES = 5_000_000  # one pose's coarse grid at most (blows x samples per blow)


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
        if gun.blows * kk > MAX_TRAIN_SAMPLES:
            raise TooLargeError(
                f"the blow train's coarse grid would hold {gun.blows * kk} samples per pose "
                f"(blows {gun.blows} x {kk} per blow), above {MAX_TRAIN_SAMPLES}",
                [{"estimate": "samples_per_rivet", "value": gun.blows * kk,
                  "limit": MAX_TRAIN_SAMPLES, "blows": gun.blows,
                  "frequency_hz": gun.frequency_hz}])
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


def samples_per_blow(gun: Gun, omega_max: float) -> int:
    """Coarse-grid samples per blow period: SAMPLES_PER_PERIOD per period of the top mode."""
    f_top = omega_max / (2 * math.pi)
    return max(8, int(math.ceil(SAMPLES_PER_PERIOD * f_top / gun.frequency_hz)))
