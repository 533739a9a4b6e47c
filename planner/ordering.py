"""Hole ordering: a travelling-salesman order over move-time costs, solved by fast-tsp.

`solve_order` solves a tour (closed) or a path (open) over any symmetric non-negative cost
matrix. `order_holes` builds the move-time costs between holes and picks an IK branch per hole.

Solver
------
fast-tsp takes integer distances in [0, 65535] (uint16). A matrix whose entries are all
integers no larger than 65534 is passed unchanged, so its optimum is exact (TSPLIB). Any other
matrix is scaled by s = 65534 / max(cost) and rounded to the nearest integer: an edge is off by
at most max(cost) / 131068, a tour of m edges by at most m max(cost) / 131068 (for move times
of at most 2 s, 15 us per leg). 65535 is kept for the dummy node below. The cost returned is
recomputed from the unscaled matrix.

Up to 20 nodes (after adding a dummy) the Held-Karp `fast_tsp.solve_tsp_exact` gives the
optimum; above that `fast_tsp.find_tour` (Or-opt / Lin-Kernighan local search) runs within the
time budget. An open path is a tour over one extra, dummy node:

* start given: the dummy costs 0 to the start and C = max + 1 to every other node. A tour whose
  dummy sits between two other nodes a, b can be turned into one with the dummy beside the
  start that is never dearer (cut the tour at the start and join b to a: that adds at most
  max, and saves C), so an optimal tour has the dummy beside the start and the path from the
  start is an optimal open path. Should the local search ever return the dummy elsewhere, that
  very repair is applied.
* no start: the dummy costs 0 to every node; the tour cut at the dummy is an optimal free path.

Branch rule
-----------
Each hole offers k_i >= 1 acceptable configurations (from the suitability module: every branch
whose vibration lies within tolerance of the best, the best first). All of them are acceptable,
so the objective is the total move time alone, and the choice is made in two exact stages:

1. The sequence: a TSP over the holes (plus the start configuration) whose pair cost is the
   minimum move time over all branch pairs of the two holes, a lower bound on the leg whatever
   branches are later chosen. fast-tsp solves it.
2. The branches: for that fixed sequence, a dynamic programme (Viterbi) over the branches of the
   visited holes, with the start (and, for a closed tour, the return to it) fixed, minimises the
   summed move time exactly. Exact ties go to the lower branch index, i.e. the lower-vibration
   configuration.

`as_given` keeps the request's sequence and runs stage 2 only.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import fast_tsp
import numpy as np

from dynamics.robot import N_DOF, Limits
from planner.errors import InvalidParameterError, RivetplanError
from planner.move_time import move_time, move_time_matrix

__all__ = ["HoleOrder", "OrderResult", "branch_cost_matrix", "order_holes", "plan_budget_s",
           "solve_order"]

log = logging.getLogger(__name__)

_CHUNK_ELEMENTS = 100_000  # configuration pairs per block of the branch cost matrix
_INT_MAX = 65535  # fast-tsp's largest distance (uint16)
_EXACT_MAX_NODES = 20  # Held-Karp up to here
# A plan's TSP budget per hole [s]. fast-tsp's `stop_when_converged` never ends its search
# early here, so a plan spends all of it; half of it was 0.27 % above the optimum at worst
# on TSPLIB's drilling instances against 0.08 % (`python bench/ordering_tsplib.py
# --plan-budgets 1e-3,5e-4`, README): a panel's cycle is worth more than its planning time.
PLAN_BUDGET_PER_HOLE_S = 1e-3
PLAN_BUDGET_RANGE_S = (0.05, 2.0)


def plan_budget_s(n_holes: int) -> float:
    """The TSP budget a plan of `n_holes` holes gives its ordering, [s] (planner.plan, and the
    placement advice's confirmation)."""
    return float(np.clip(n_holes * PLAN_BUDGET_PER_HOLE_S, *PLAN_BUDGET_RANGE_S))


@dataclass(frozen=True)
class OrderResult:
    """A tour or open path over the nodes of a cost matrix.

    order : tuple of int -- every node once; begins at the start node when one is given
        (for a closed tour without a start, at node 0)
    cost : float -- the summed cost of the path (of the tour, with the closing edge), in the
        unit of the cost matrix
    closed : bool
    solver : str -- "trivial", "fast_tsp.solve_tsp_exact" or "fast_tsp.find_tour"
    wall_time_s : float, [s] -- validation, scaling and solve
    scale : float -- integer units per cost unit handed to fast-tsp (1.0: unscaled, exact)
    """

    order: tuple[int, ...]
    cost: float
    closed: bool
    solver: str
    wall_time_s: float
    scale: float


def _validated_cost(cost) -> np.ndarray:
    try:
        c = np.array(cost, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"cost must be a numeric matrix: {exc}", [{"field": "cost"}]
        ) from exc
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] == 0:
        raise InvalidParameterError(
            f"cost must be a non-empty square matrix, got shape {c.shape}",
            [{"field": "cost", "shape": list(c.shape)}],
        )
    checks = (
        (~np.isfinite(c), "is not finite"),
        (c < 0, "is negative; costs must be >= 0"),
    )
    for mask, what in checks:
        bad = np.argwhere(mask)
        if bad.size:
            i, j = (int(x) for x in bad[0])
            raise InvalidParameterError(
                f"cost[{i}, {j}] = {float(c[i, j])!r} {what}",
                [{"field": "cost", "index": [i, j], "value": float(c[i, j])}],
            )
    tol = 1e-9 * float(c.max())
    bad = np.argwhere(np.abs(c - c.T) > tol)
    if bad.size:
        i, j = (int(x) for x in bad[0])
        cij, cji = float(c[i, j]), float(c[j, i])
        raise InvalidParameterError(
            f"cost[{i}, {j}] = {cij!r} differs from cost[{j}, {i}] = {cji!r}; "
            "the cost matrix must be symmetric",
            [{"field": "cost", "index": [i, j], "value": [cij, cji]}],
        )
    c = 0.5 * (c + c.T)
    np.fill_diagonal(c, 0.0)  # never travelled
    return c


def _scaled(c: np.ndarray) -> tuple[np.ndarray, float]:
    top = _INT_MAX - 1
    peak = float(c.max())
    integral = bool(np.all(c == np.rint(c)))
    scale = 1.0 if peak == 0.0 or (integral and peak <= top) else top / peak
    return np.rint(c * scale).astype(np.int64), scale


def _tour(ci: np.ndarray, budget_s: float, **options) -> tuple[list[int], str]:
    n = len(ci)
    if n == 1:
        tour, name = [0], "trivial"
    elif n <= _EXACT_MAX_NODES:
        tour, name = fast_tsp.solve_tsp_exact(ci), "fast_tsp.solve_tsp_exact"
    else:
        tour = fast_tsp.find_tour(ci, max(budget_s, 1e-3), **options)
        name = "fast_tsp.find_tour"
    tour = [int(i) for i in tour]
    if sorted(tour) != list(range(n)):
        raise RivetplanError(
            f"{name} returned a tour that is not a permutation of {n} nodes",
            [{"tour": tour}],
        )
    return tour, name


def _path_cost(c: np.ndarray, order: list[int], closed: bool) -> float:
    idx = np.asarray(order)
    total = float(c[idx[:-1], idx[1:]].sum())
    return total + float(c[idx[-1], idx[0]]) if closed and len(idx) > 1 else total


def _open_path(c: np.ndarray, tour: list[int], start: int | None) -> list[int]:
    """Cut a tour over the nodes plus a dummy (node n) into an open path."""
    n = len(c)
    k = tour.index(n)
    cycle = tour[k + 1 :] + tour[:k]  # the real nodes, in tour order, from the dummy's right
    if start is None or cycle[0] == start:
        return cycle
    if cycle[-1] == start:
        return cycle[::-1]
    log.debug("dummy node not beside the start %d: cutting the tour at the start", start)
    s = cycle.index(start)
    ring = cycle[s:] + cycle[:s]  # start first, cyclic
    # drop the dearer of the start's two ring edges
    return ring if c[start, ring[-1]] >= c[start, ring[1]] else [start] + ring[:0:-1]


def solve_order(
    cost,
    start: int | None = None,
    closed: bool = False,
    time_limit_s: float = 1.0,
    *,
    stop_when_converged: bool = True,
    max_threads: int | None = 1,
    restarts: int = 1,
) -> OrderResult:
    """The least-cost tour (closed) or open path through every node of a cost matrix.

    Parameters
    ----------
    cost : array_like, shape (n, n), float or int, any unit (s, m)
        Symmetric (to 1e-9 of its largest entry), finite, >= 0; the diagonal is ignored.
    start : int, optional
        The node the path (or tour) begins at; an open path without one has free ends.
    closed : bool
        A tour back to the first node instead of an open path.
    time_limit_s : float, [s]
        Wall-clock budget, validation included (fast-tsp's `duration_seconds` gets the rest).
    stop_when_converged : bool
        Let `fast_tsp.find_tour` return before the budget once its search has converged.
    max_threads : int or None
        `fast_tsp.find_tour`'s threads (None: one fewer than the cores).
    restarts : int
        Independent `fast_tsp.find_tour` runs sharing the budget; the cheapest tour is kept
        (its search is randomised: on a loaded machine three shorter runs miss less often).

    Returns
    -------
    OrderResult
        The integer scaling and the exact cases are described in the module docstring.

    Raises
    ------
    InvalidParameterError
        A matrix that is not square, finite, non-negative and symmetric (the message names the
        first offending entry), a start out of range, or a budget that is not > 0.
    """
    t0 = time.perf_counter()
    c = _validated_cost(cost)
    n = len(c)
    if start is not None and (
        isinstance(start, bool) or not (isinstance(start, int | np.integer) and 0 <= start < n)
    ):
        raise InvalidParameterError(
            f"start must be a node index in [0, {n}), got {start!r}",
            [{"field": "start", "value": repr(start)}],
        )
    if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 1:
        raise InvalidParameterError(
            f"restarts must be an integer >= 1, got {restarts!r}",
            [{"field": "restarts", "value": repr(restarts)}],
        )
    if not (np.isfinite(time_limit_s) and time_limit_s > 0):
        raise InvalidParameterError(
            f"time_limit_s must be finite and > 0, got {time_limit_s!r}",
            [{"field": "time_limit_s", "value": repr(time_limit_s)}],
        )
    start = None if start is None else int(start)
    ci, scale = _scaled(c)
    if not closed and n > 1:
        dummy = 0 if start is None else int(ci.max()) + 1
        ci = np.pad(ci, ((0, 1), (0, 1)), constant_values=dummy)
        ci[-1, -1] = 0
        if start is not None:
            ci[start, -1] = ci[-1, start] = 0
    # fast-tsp overshoots its deadline by a few ms: keep 1 % + 5 ms for that and the cut
    deadline = t0 + 0.99 * time_limit_s - 0.005
    options = {"stop_when_converged": stop_when_converged, "max_threads": max_threads}
    runs = restarts if len(ci) > _EXACT_MAX_NODES else 1
    best = None
    for k in range(runs):
        tour, name = _tour(ci, (deadline - time.perf_counter()) / (runs - k), **options)
        length = int(ci[tour, np.roll(tour, -1)].sum())
        if best is None or length < best[0]:
            best = (length, tour)
    tour = best[1]
    if closed or n == 1:
        first = tour.index(0 if start is None else start)
        order = tour[first:] + tour[:first]
    else:
        order = _open_path(c, tour, start)
    wall = time.perf_counter() - t0
    result = OrderResult(tuple(order), _path_cost(c, order, closed), closed, name, wall, scale)
    log.debug(
        "solve_order n=%d closed=%s: cost %.6g (%s, %.3f s)", n, closed, result.cost, name, wall
    )
    return result


@dataclass(frozen=True, eq=False)
class HoleOrder:
    """The order of the holes and the configuration chosen for each.

    order : tuple of int, length n -- hole indices in visiting order (a permutation of 0..n-1)
    branch : tuple of int, length n -- per hole (by hole index): the row of its candidates chosen
    q : ndarray, shape (n, 3), [rad] -- per hole (by hole index): the chosen configuration
    leg_times : ndarray, shape (n,) open or (n + 1,) closed, [s] -- leg k ends at hole
        ``order[k]``; the start is ``start_q``; a closed plan's last leg returns to ``start_q``
    total_time : float, [s] -- sum of `leg_times`
    closed : bool -- whether the plan returns to the start configuration
    solver : str -- "as_given" or the `OrderResult.solver` of the sequence
    solver_wall_time_s : float, [s] -- wall time of the TSP solve (0 for as_given)
    """

    order: tuple[int, ...]
    branch: tuple[int, ...]
    q: np.ndarray
    leg_times: np.ndarray
    total_time: float
    closed: bool
    solver: str
    solver_wall_time_s: float

    @property
    def q_visits(self) -> np.ndarray:
        """The chosen configurations in visiting order, ndarray shape (n, 3), [rad]."""
        return self.q[list(self.order)]


def _as_candidates(candidates) -> list[np.ndarray]:
    out = []
    for i, c in enumerate(candidates):
        arr = np.asarray(c, dtype=float)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != N_DOF or arr.shape[0] == 0:
            raise InvalidParameterError(
                f"candidates[{i}] must have shape (k, {N_DOF}) with k >= 1, got {arr.shape}",
                [{"field": "candidates", "hole": i, "shape": list(arr.shape)}],
            )
        if not np.all(np.isfinite(arr)):
            raise InvalidParameterError(
                f"candidates[{i}] must be finite, got {arr.tolist()}",
                [{"field": "candidates", "hole": i, "value": arr.tolist()}],
            )
        out.append(arr)
    return out


def branch_cost_matrix(candidates, start_q, limits: Limits) -> np.ndarray:
    """Per pair of holes, the least move time over their branch pairs.

    Parameters
    ----------
    candidates : sequence of ndarray, each shape (k_i, 3), [rad]
    start_q : ndarray, shape (3,), [rad]
    limits : Limits

    Returns
    -------
    ndarray, shape (n + 1, n + 1), [s]
        Nodes 0..n-1 are the holes, node n the start; symmetric, zero diagonal.
    """
    cands = _as_candidates(candidates) + [np.asarray(start_q, dtype=float).reshape(1, N_DOF)]
    configs = np.concatenate(cands)
    sizes = np.array([len(c) for c in cands])
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    n_nodes, n_cfg = len(cands), len(configs)
    out = np.empty((n_nodes, n_nodes))
    node = 0
    while node < n_nodes:  # row blocks of whole holes, against the holes from `node` on
        col0 = offsets[node]
        per_block = max(1, _CHUNK_ELEMENTS // (n_cfg - col0))
        stop = node + 1
        while stop < n_nodes and offsets[stop] + sizes[stop] - col0 <= per_block:
            stop += 1
        rows = configs[col0 : offsets[stop - 1] + sizes[stop - 1]]
        t = move_time_matrix(rows, limits, targets=configs[col0:])
        t = np.minimum.reduceat(t, offsets[node:] - col0, axis=1)
        block = np.minimum.reduceat(t, offsets[node:stop] - col0, axis=0)
        out[node:stop, node:] = block
        out[node:, node:stop] = block.T  # move times are exactly symmetric
        node = stop
    np.fill_diagonal(out, 0.0)
    return out


def _best_branches(cands, seq, start_q, limits, closed):
    """Viterbi over the branches of the holes in `seq`: exact least total move time.

    Every step's move times in one batched call (the holes' branches padded to the most any
    has; a padded branch is never a move's end nor, at +inf, a path's best)."""
    first = cands[seq[0]]
    value = move_time(start_q, first, limits)  # (k,)
    back = []
    if len(seq) > 1:
        k = max(len(cands[h]) for h in seq)
        padded = np.zeros((len(seq), k, N_DOF))
        real = np.zeros((len(seq), k), dtype=bool)
        for i, h in enumerate(seq):
            padded[i, : len(cands[h])] = cands[h]
            real[i, : len(cands[h])] = True
        steps = move_time(padded[:-1, :, None, :], padded[1:, None, :, :], limits)
        steps[~(real[:-1, :, None] & real[1:, None, :])] = np.inf
    for i, cur in enumerate(seq[1:]):
        step = steps[i, : len(cands[seq[i]]), : len(cands[cur])]  # (kp, kc)
        total = value[:, None] + step
        arg = np.argmin(total, axis=0)  # first minimum: ties go to the lower branch
        back.append(arg)
        value = total[arg, np.arange(total.shape[1])]
    if closed:
        value = value + move_time(cands[seq[-1]], start_q, limits)
    pick = [int(np.argmin(value))]
    for arg in reversed(back):
        pick.append(int(arg[pick[-1]]))
    pick.reverse()
    return pick


def order_holes(
    candidates,
    start_q,
    limits: Limits,
    closed: bool = False,
    as_given: bool = False,
    time_limit_s: float = 1.0,
) -> HoleOrder:
    """Order the holes and choose one configuration for each, minimising total move time.

    Parameters
    ----------
    candidates : sequence of ndarray, each shape (k_i, 3), [rad]
        Per hole, its acceptable configurations, least vibration first.
    start_q : ndarray, shape (3,), [rad]
        Where the arm is before the first hole.
    limits : Limits
        velocity, acceleration and jerk limits that time every move (`move_time`).
    closed : bool
        Return to `start_q` after the last hole.
    as_given : bool
        Keep the request's order; only the branches are chosen.
    time_limit_s : float, [s]
        Budget of the TSP solve.

    Returns
    -------
    HoleOrder
        Never drops nor repeats a hole. The branch rule is in the module docstring.
    """
    cands = _as_candidates(candidates)
    q_start = np.asarray(start_q, dtype=float)
    if q_start.shape != (N_DOF,) or not np.all(np.isfinite(q_start)):
        raise InvalidParameterError(
            f"start_q must be a finite array of shape ({N_DOF},), got {q_start.tolist()}",
            [{"field": "start_q", "value": q_start.tolist()}],
        )
    n = len(cands)
    if n == 0:
        return HoleOrder((), (), np.zeros((0, N_DOF)), np.zeros(0), 0.0, closed, "empty", 0.0)
    if as_given:
        seq, solver, wall = list(range(n)), "as_given", 0.0
    else:
        cost = branch_cost_matrix(cands, q_start, limits)
        res = solve_order(cost, start=n, closed=closed, time_limit_s=time_limit_s)
        seq = list(res.order[1:])  # res.order begins at the start node n
        solver, wall = res.solver, res.wall_time_s
    pick = _best_branches(cands, seq, q_start, limits, closed)
    q_seq = np.array([cands[h][b] for h, b in zip(seq, pick, strict=True)])
    path = np.vstack([q_start, q_seq] + ([q_start] if closed else []))
    legs = move_time(path[:-1], path[1:], limits)
    branch = [0] * n
    q = np.empty((n, N_DOF))
    for h, b in zip(seq, pick, strict=True):
        branch[h] = b
        q[h] = cands[h][b]
    q.setflags(write=False)
    legs.setflags(write=False)
    log.debug("ordered %d holes: %.4f s of moves (%s, %.3f s)", n, legs.sum(), solver, wall)
    return HoleOrder(
        order=tuple(int(h) for h in seq),
        branch=tuple(branch),
        q=q,
        leg_times=legs,
        total_time=float(legs.sum()),
        closed=closed,
        solver=solver,
        solver_wall_time_s=wall,
    )
