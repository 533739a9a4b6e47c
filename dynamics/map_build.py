"""The workspace search behind the vibration map: peak riveting response on a joint grid, fast.

The grid is every combination of q1, q2, q3 on [0, 2 pi). Two facts make it cheap, both exact:

- M(q), hence the modes and the blow train's modal response, does not depend on q1 (turning
  the whole arm about the joint-1 axis), and J(q) = Rz(q1) J(0, q2, q3). With the gun's push
  direction e fixed in the base frame, the pose (q1, q2, q3) responds like (0, q2, q3) pushed
  along e' = Rz(-q1) e, and |J delta| is the same in either frame. So one `BlowTrain` serves
  the unique (q2, q3) pairs and every q1 is only another set of output rows ("load case").
- The response is linear, so each load case's output rows are Phi * b and J0 Phi * b with the
  modal loads b = Phi^T J0^T e' F0.

Peaks are found as `dynamics.response.peaks` finds them (a float32 grid of 16 samples per
period of the top mode, then Newton on the exact float64 response), with a tighter choice of
which sampled maxima to refine: the vertex of the parabola through each local maximum and its
two neighbours estimates the true local peak to about (w dt)^4 / 40 of it, so only maxima whose
estimate comes within PARABOLA_SAFETY times that of the best estimate are refined, about one
per quantity instead of seven; Newton starts from the vertex and needs two steps. Every value
returned is the exact response at some instant of the window, so it never exceeds the true
peak. Quantities of no physical size (below TINY of the largest joint peak of their load case,
e.g. joints 2 and 3 when the gun pushes along the joint axes) are refined at their largest
sample only.

Pairs are sorted by their top frequency so that each chunk's coarse grid fits its modes, chunks
are sized to a memory budget and spread over worker processes (`concurrent.futures`).
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from dynamics.blow_train import samples_per_blow
from dynamics.impact import Gun
from dynamics.kinematics import jacobian
from dynamics.modal import modal_analysis
from dynamics.peaks import train_peaks
from dynamics.robot import RobotModel

log = logging.getLogger(__name__)

CHUNK_BYTES = 24_000_000  # working memory of one chunk (float32 samples of every output)
PARALLEL_MIN_POSES = 20_000  # with workers=None, smaller grids are built in this process

ProgressCallback = Callable[[int, int], None]


def grid_angles(count: int) -> np.ndarray:
    """The `count` equally spaced angles k 2 pi / count on [0, 2 pi), shape (count,), [rad]."""
    return np.arange(count) * (2.0 * math.pi / count)


def load_directions(direction: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """The push direction seen from the arm turned by q1: e' = Rz(-q1) e.

    direction : ndarray, shape (3,) -- unit push direction in the base frame
    q1 : ndarray, shape (r,), [rad] -> ndarray, shape (r, 3)
    """
    c, s = np.cos(q1), np.sin(q1)
    # quarter turns exactly: cos(pi/2) is 6e-17 in floating point, not the 0 of the grid angle
    c, s = (np.where(np.abs(x) < 1e-15, 0.0, x) for x in (c, s))
    ex, ey, ez = direction
    return np.stack([c * ex + s * ey, -s * ex + c * ey, np.full_like(q1, ez)], axis=-1)


def _chunks(omega_top: np.ndarray, n_cases: int, gun: Gun, budget: int) -> list[np.ndarray]:
    """Pairs (sorted by top frequency, given ascending) grouped so each chunk fits `budget`.

    omega_top : ndarray, shape (m,), [rad/s], ascending -> list of index arrays into it
    """
    per_sample = n_cases * (6 + 4 + 1 + 6) * 4  # float32 outputs, magnitudes, mask, slack
    chunks, start = [], 0
    m = omega_top.size
    while start < m:
        stop = start + 1
        while stop < m:
            s = gun.blows * samples_per_blow(gun, float(omega_top[stop])) + 1
            if (stop - start + 1) * s * per_sample > budget:
                break
            stop += 1
        chunks.append(np.arange(start, stop))
        start = stop
    return chunks


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def grid_response(
    robot: RobotModel,
    gun: Gun,
    counts: tuple[int, int, int],
    *,
    workers: int | None = None,
    chunk_bytes: int = CHUNK_BYTES,
    progress: ProgressCallback | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequencies and peak response at every pose of a periodic joint grid.

    robot : RobotModel; gun : Gun (its push_direction() is the load, fixed in the base frame)
    counts : (n1, n2, n3) -- grid points per joint over [0, 2 pi), see `grid_angles`
    workers : processes to spread the chunks over; None: every core for grids of at least
        PARALLEL_MIN_POSES poses, else this process; 1: this process
    chunk_bytes : working-memory budget of one chunk [bytes]
    progress : called as progress(poses_done, poses_total) after every chunk
    -> natural_frequencies_hz : ndarray, shape (n1, n2, n3, 3), [Hz];
       peaks : ndarray, shape (n1, n2, n3, 4) -- peak |delta_1..3| [rad], peak |tip| [m]
    """
    n1, n2, n3 = counts
    q1, q2, q3 = grid_angles(n1), grid_angles(n2), grid_angles(n3)
    pairs = np.stack(np.meshgrid(q2, q3, indexing="ij"), axis=-1).reshape(-1, 2)
    q0 = np.column_stack([np.zeros(len(pairs)), pairs])
    modes = modal_analysis(robot, q0)
    jphi = jacobian(robot, q0) @ modes.shapes  # (m, 3 xyz, p)
    loads = load_directions(gun.push_direction(), q1)  # (r, 3)
    b = np.einsum("mki,rk->mri", jphi, loads) * gun.force_n  # (m, r, p) modal loads
    outputs = np.concatenate(
        [modes.shapes[:, None] * b[:, :, None, :], jphi[:, None] * b[:, :, None, :]], axis=2
    )  # (m, r, 6, p)
    order = np.argsort(modes.omega[:, -1], kind="stable")
    chunks = [order[c] for c in _chunks(modes.omega[order, -1], n1, gun, chunk_bytes)]
    if workers is None:
        workers = default_workers() if n1 * n2 * n3 >= PARALLEL_MIN_POSES else 1
    workers = max(1, min(int(workers), len(chunks)))
    peaks = np.empty((len(pairs), n1, 4))
    total, done = n1 * len(pairs), 0
    start = time.perf_counter()
    if workers == 1:
        for sl in chunks:
            peaks[sl] = train_peaks(modes.omega[sl], outputs[sl], gun)
            done += sl.size * n1
            if progress is not None:
                progress(done, total)
    else:
        with ProcessPoolExecutor(workers, mp_context=_pool_context()) as pool:
            futures = {
                pool.submit(train_peaks, modes.omega[sl], outputs[sl], gun): sl for sl in chunks
            }
            for future in as_completed(futures):
                sl = futures[future]
                peaks[sl] = future.result()
                done += sl.size * n1
                if progress is not None:
                    progress(done, total)
    log.info(
        "grid response: %d poses (%d pairs x %d q1) in %.2f s, %d chunks, %d workers",
        total,
        len(pairs),
        n1,
        time.perf_counter() - start,
        len(chunks),
        workers,
    )
    freqs = np.broadcast_to(modes.frequencies_hz.reshape(1, n2, n3, -1), (n1, n2, n3, 3))
    peaks = np.moveaxis(peaks.reshape(n2, n3, n1, 4), 2, 0)
    return np.ascontiguousarray(freqs), np.ascontiguousarray(peaks)


def _pool_context():
    """fork where the platform has it: the workers inherit the imported modules at once."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else None)
