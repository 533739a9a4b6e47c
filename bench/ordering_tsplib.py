"""Benchmark `planner.ordering.solve_order` on TSPLIB drilling instances (prints figures).

Every *.tsp in the data directory (``shared/data/tsplib`` beside the repository, or
``$RIVETPLAN_TSPLIB_DIR``) is read (EUC_2D: d = nint(sqrt(dx^2 + dy^2))), solved as a closed
tour within 1 s (<= 1000 nodes) or 2 s (larger), and compared with the proven optimum of
``solutions.txt``; a nearest-neighbour tour (fast-tsp's) is shown beside it.

With ``--plan-budgets 1e-3,5e-4``, each instance of <= 1000 nodes is instead solved as a plan
orders its holes (one fast-tsp run, a budget of that many seconds per node within
`planner.ordering.PLAN_BUDGET_RANGE_S`), ``--repeats`` times per budget: the median and worst
gap per budget show what a plan's budget buys.

Usage: ``python bench/ordering_tsplib.py [--restarts K] [--full-budget] [NAME ...]``
       ``python bench/ordering_tsplib.py --plan-budgets 1e-3,5e-4 [--repeats 5] [NAME ...]``
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import fast_tsp
import numpy as np

from planner.ordering import PLAN_BUDGET_RANGE_S, solve_order

ACCEPT = ((1000, 1.0, 0.1), (10**9, 2.0, 1.0))  # (max nodes, budget [s], max gap [%])


def data_dir() -> Path:
    env = os.environ.get("RIVETPLAN_TSPLIB_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared/data/tsplib"


def read_tsp(path: Path) -> np.ndarray:
    """Node coordinates of an EUC_2D instance, ndarray shape (n, 2)."""
    header, coords, in_coords = {}, [], False
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line == "EOF":
            continue
        if line.startswith("NODE_COORD_SECTION"):
            in_coords = True
        elif in_coords:
            _, x, y = line.split()[:3]
            coords.append((float(x), float(y)))
        elif ":" in line:
            key, value = line.split(":", 1)
            header[key.strip()] = value.strip()
    if header.get("EDGE_WEIGHT_TYPE") != "EUC_2D":
        raise ValueError(f"{path.name}: EDGE_WEIGHT_TYPE {header.get('EDGE_WEIGHT_TYPE')}")
    xy = np.array(coords)
    if len(xy) != int(header["DIMENSION"]):
        raise ValueError(f"{path.name}: {len(xy)} nodes, DIMENSION {header['DIMENSION']}")
    return xy


def euc_2d(xy: np.ndarray) -> np.ndarray:
    """TSPLIB's nint(Euclidean distance), ndarray shape (n, n), int64."""
    diff = xy[:, None, :] - xy[None, :, :]
    return np.floor(np.sqrt((diff**2).sum(-1)) + 0.5).astype(np.int64)


def tour_length(d: np.ndarray, tour) -> int:
    t = np.asarray(tour)
    return int(d[t, np.roll(t, -1)].sum())


def read_solutions(path: Path) -> dict[str, int]:
    out = {}
    for line in path.read_text().splitlines():
        if ":" in line:
            name, value = line.split(":", 1)
            out[name.strip()] = int(value.strip())
    return out


def plan_budgets(files, optima, per_hole: list[float], repeats: int) -> None:
    """Median / worst gap [%] over `repeats` plan-like runs per budget per node."""
    print(f"plan-like runs (1 restart), {repeats} per budget; gap % median / worst")
    print(f"{'instance':<9}{'n':>6}" + "".join(f"{f'{b:g} s/node':>22}" for b in per_hole))
    worst = dict.fromkeys(per_hole, 0.0)
    for path in files:
        d = euc_2d(read_tsp(path))
        n = len(d)
        if n > 1000:
            continue
        cells = []
        for b in per_hole:
            budget = float(np.clip(n * b, *PLAN_BUDGET_RANGE_S))
            gaps = [100.0 * (tour_length(d, solve_order(d, closed=True, time_limit_s=budget)
                                         .order) / optima[path.stem] - 1.0)
                    for _ in range(repeats)]
            worst[b] = max(worst[b], max(gaps))
            cells.append(f"{np.median(gaps):7.3f} / {max(gaps):6.3f} ({budget:.2f} s)")
        print(f"{path.stem:<9}{n:>6}" + "".join(f"{c:>22}" for c in cells), flush=True)
    print("worst gap: " + ", ".join(f"{b:g} s/node {g:.3f} %" for b, g in worst.items()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="instances (default: all)")
    parser.add_argument(
        "--restarts", type=int, default=3, help="fast-tsp runs sharing the budget (best kept)"
    )
    parser.add_argument(
        "--full-budget", action="store_true", help="stop_when_converged=False (use all the time)"
    )
    parser.add_argument("--plan-budgets", help="comma-separated budgets [s per node]: "
                        "plan-like runs instead (module docstring)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per plan budget")
    args = parser.parse_args()
    root = data_dir()
    optima = read_solutions(root / "solutions.txt")
    files = sorted(root.glob("*.tsp"), key=lambda p: (len(read_tsp(p)), p.stem))
    if args.names:
        files = [p for p in files if p.stem in args.names]
    if args.plan_budgets:
        plan_budgets(files, optima, [float(b) for b in args.plan_budgets.split(",")],
                     args.repeats)
        return
    print(f"data: {root}   restarts: {args.restarts}   full budget: {args.full_budget}")
    head = f"{'instance':<9}{'n':>6}{'tour':>9}{'optimum':>9}{'gap %':>8}{'time s':>8}"
    print(f"{head}{'budget':>8}{'NN gap %':>10}  ok")
    misses = 0
    for path in files:
        xy = read_tsp(path)
        d = euc_2d(xy)
        n = len(d)
        budget, max_gap = next((b, g) for m, b, g in ACCEPT if n <= m)
        res = solve_order(
            d,
            closed=True,
            time_limit_s=budget,
            stop_when_converged=not args.full_budget,
            restarts=args.restarts,
        )
        if sorted(res.order) != list(range(n)):
            raise SystemExit(f"{path.stem}: the tour is not a permutation")
        best, elapsed = tour_length(d, res.order), res.wall_time_s
        opt = optima[path.stem]
        gap = 100.0 * (best / opt - 1.0)
        nn_gap = 100.0 * (tour_length(d, fast_tsp.greedy_nearest_neighbor(d)) / opt - 1.0)
        ok = gap <= max_gap and elapsed <= budget
        misses += not ok
        print(
            f"{path.stem:<9}{n:>6}{best:>9}{opt:>9}{gap:>8.3f}{elapsed:>8.3f}{budget:>8.1f}"
            f"{nn_gap:>10.2f}  {'yes' if ok else 'NO'}"
        )
    print(f"acceptance: {len(files) - misses}/{len(files)} instances within gap and budget")


if __name__ == "__main__":
    main()
