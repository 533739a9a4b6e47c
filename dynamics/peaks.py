"""Peak response of n poses under r load cases to the blow train, exact to rounding.

Peaks are found on a float32 grid of 16 samples per period of the top mode, then refined by
Newton's method on the exact float64 response. Which sampled maxima to refine: the vertex of
the parabola through each local maximum and its two neighbours estimates the true local peak to
about (w dt)^4 / 40 of it, so only maxima whose estimate comes within PARABOLA_SAFETY times
that of the best estimate are refined, about one per quantity; Newton starts from the vertex
and needs NEWTON_STEPS steps. Every value
returned is the exact response at some instant of the window, so it never exceeds the true
peak. Quantities of no physical size (below TINY of the largest joint peak of their load case,
e.g. joints 2 and 3 when the gun pushes along the joint axes) are refined at their largest
sample only.
"""

from __future__ import annotations

import math

import numpy as np

from dynamics.blow_train import BlowTrain, samples_per_blow
from dynamics.impact import Gun

PARABOLA_SAFETY = 10.0  # refine every maximum whose vertex estimate is this close to the best
NEWTON_STEPS = (
    3  # from the parabola's vertex; 2 leave 32 of 186,624 peaks of the 10-deg map 1e-7 low
)
TINY = 1e-9  # a quantity below TINY x the largest joint peak of its load case is refined once
BLOCK_SAMPLES = 2_000_000  # poses x coarse samples per block: about 100 MB of float32 work


def train_peaks(omega: np.ndarray, outputs: np.ndarray, gun: Gun) -> np.ndarray:
    """Peak |delta_j| (3) and |tip| (1) of n poses under r load cases each, in blocks of
    poses small enough that a block's coarse grid holds at most BLOCK_SAMPLES samples per load
    case (the memory does not grow with the blow count times the pose count).

    omega : ndarray, shape (n, p), [rad/s]; outputs : ndarray, shape (n, r, 6, p)
    -> ndarray, shape (n, r, 4) (see `_train_peaks`)
    """
    omega = np.asarray(omega, dtype=float)
    n = omega.shape[0]
    per_pose = gun.blows * samples_per_blow(gun, float(omega.max())) + 1 if n else 1
    block = max(1, BLOCK_SAMPLES // per_pose)
    if n <= block:
        return _train_peaks(omega, outputs, gun)
    return np.concatenate([_train_peaks(omega[i:i + block], outputs[i:i + block], gun)
                           for i in range(0, n, block)])


def _train_peaks(omega: np.ndarray, outputs: np.ndarray, gun: Gun) -> np.ndarray:
    """Peak |delta_j| (3) and |tip| (1) of n poses under r load cases each.

    omega : ndarray, shape (n, p), [rad/s] -- modal frequencies
    outputs : ndarray, shape (n, r, 6, p) -- modal coordinates to (delta_1..3 [rad], tip [m]),
        load included
    gun : Gun -- blow rate, count, pulse width and damping ratio
    -> ndarray, shape (n, r, 4): peak |delta_1..3| [rad], peak |tip| [m]
    """
    train = BlowTrain(omega, gun.damping_ratio, gun)
    t, eta = train.sampled(samples_per_blow(gun, float(omega.max())))
    n, r = outputs.shape[:2]
    n_samples = t.size
    dt = float(t[1] - t[0])
    theta = float(omega.max()) * dt  # phase advance of the top mode per sample [rad]
    slack = 3.0 * (1.0 - math.cos(0.5 * min(theta, math.pi)))
    tol = PARABOLA_SAFETY * theta**4 / 40.0

    y2 = _sampled_squares(outputs, eta)  # (n, r, 6, S): rows 0-3 delta_j^2, |tip|^2
    best2 = y2[:, :, :4].max(axis=-1)  # (n, r, 4)
    joint_scale = best2[..., :3].max(axis=-1, keepdims=True)
    scale = np.concatenate([np.broadcast_to(joint_scale, (n, r, 3)), best2[..., 3:]], axis=-1)
    tiny = best2 <= TINY**2 * scale
    threshold = np.where(tiny, np.where(best2 > 0, best2, np.inf), (1.0 - slack) ** 2 * best2)
    row, ti = np.divmod(np.flatnonzero(y2[:, :, :4] >= threshold[..., None]), n_samples)
    flat = y2.reshape(-1, n_samples)
    row, ti, off, est = _local_maxima(flat, (row // 4) * 6 + row % 4, ti, slack)
    row = (row // 6) * 4 + row % 6  # back to (pose, case, quantity) rows
    est_best = _segment_max(est, row, n * r * 4)
    keep = est >= (1.0 - tol) * est_best[row]
    row, ti, off = row[keep], ti[keep], off[keep]

    peak2 = _refine(train, outputs, t, dt, row, ti, off)
    # a row without candidates sampled as zero everywhere: no load reaches it
    return _segment_max(np.sqrt(peak2), row, n * r * 4).reshape(n, r, 4)


def _sampled_squares(outputs: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """Squared outputs on the coarse grid, float32, shape (n, r, 6, S).

    Rows 0-2: delta_j^2, row 3: |tip|^2, rows 4-5: scratch. Scaled by the chunk's largest
    output (only ratios are used here) so that small loads cannot underflow float32.
    """
    big = float(np.abs(outputs).max())
    o = (outputs / (big if big > 0 else 1.0)).astype(np.float32)
    y = o @ eta[:, None]
    np.square(y, out=y)
    y[:, :, 3] += y[:, :, 4]
    y[:, :, 3] += y[:, :, 5]
    return y


def _local_maxima(flat: np.ndarray, row: np.ndarray, ti: np.ndarray, slack: float):
    """Keep the sampled local maxima among the candidates; parabola vertex of each.

    flat : ndarray, shape (rows, S), float32 -- squared magnitudes
    row, ti : ndarray, shape (c,) -- candidate row and sample index
    -> row, ti, off (vertex offset in samples, in [-1/2, 1/2]), est (estimated local peak of
    the magnitude, in the scaled units of `flat`)
    """
    n_samples = flat.shape[1]
    c = np.sqrt(flat[row, ti])
    left = np.where(ti > 0, np.sqrt(flat[row, np.maximum(ti - 1, 0)]), -np.inf)
    right = np.where(
        ti < n_samples - 1, np.sqrt(flat[row, np.minimum(ti + 1, n_samples - 1)]), -np.inf
    )
    keep = (c >= left) & (c >= right)
    row, ti, c, left, right = row[keep], ti[keep], c[keep], left[keep], right[keep]
    interior = np.isfinite(left) & np.isfinite(right)
    lo, mid, hi = (np.where(interior, a, 0.0).astype(float) for a in (left, c, right))
    den = lo - 2.0 * mid + hi
    ok = interior & (den < 0)
    den = np.where(ok, den, -1.0)
    off = np.where(ok, 0.5 * (lo - hi) / den, 0.0)
    # at the window's ends (or on a float32 plateau) the sampled value bounds the peak only
    # to within the sampling slack: keep such maxima unless another is clearly larger
    est = np.where(ok, mid - (lo - hi) ** 2 / (8.0 * den), c.astype(float) / (1.0 - slack))
    return row, ti, off, est


def _segment_max(values: np.ndarray, row: np.ndarray, size: int) -> np.ndarray:
    """Largest value per row (row sorted ascending), zero where a row has none: shape (size,)."""
    out = np.zeros(size)
    if row.size:
        starts = np.flatnonzero(np.r_[True, row[1:] != row[:-1]])
        out[row[starts]] = np.maximum.reduceat(values, starts)
    return out


def _refine(train, outputs, t, dt, row, ti, off) -> np.ndarray:
    """Newton on the exact squared quantity from each vertex; largest value met, shape (c,)."""
    n_cases = outputs.shape[1]
    pose_case, qty = np.divmod(row, 4)
    pose, case = np.divmod(pose_case, n_cases)
    chosen = outputs[pose, case]  # (c, 6, p)
    rows = np.zeros((row.size, 3, outputs.shape[-1]))
    joint = qty < 3
    rows[joint, 0] = chosen[joint, qty[joint]]
    rows[~joint] = chosen[~joint, 3:6]
    lo = np.maximum(t[ti] - dt, 0.0)
    hi = np.minimum(t[ti] + dt, t[-1])
    tt = np.clip(t[ti] + off * dt, lo, hi)
    best = np.zeros(row.size)
    for step in range(NEWTON_STEPS + 1):
        x, v, a = train.state(tt, pose)
        y = np.einsum("ckp,cp->ck", rows, x)
        best = np.maximum(best, (y**2).sum(-1))
        if step == NEWTON_STEPS:
            break
        yd = np.einsum("ckp,cp->ck", rows, v)
        ydd = np.einsum("ckp,cp->ck", rows, a)
        grad = 2.0 * (y * yd).sum(-1)
        curv = 2.0 * ((yd**2).sum(-1) + (y * ydd).sum(-1))
        concave = curv < 0
        tt = np.clip(tt - np.where(concave, grad / np.where(concave, curv, -1.0), 0.0), lo, hi)
    return best
