"""PNG pictures of the advice (matplotlib, Agg): they draw core results and compute nothing.

- `placement_png`: the screening objective over two axes of the search region (each cell the
  best over the other axes; grey where every candidate leaves a hole unreachable), the best
  confirmed frame and the pattern's own marked with their confirmed objective (which adds the
  firing waits to the cycle, so it is larger than the screening's);
- `blow_rate_png`: peak tip deflection against the blow rate, the pattern's worst and the
  worst holes', the requested and the best rate marked;
- `region_png`: the suitable region of the front workspace, an x-z and an x-y section.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from app.plots import CLASS_COLOURS, _png
from planner.advice.region import AXES
from planner.errors import InvalidParameterError
from planner.suitability import CLASSES

AXIS_LABELS = {"x": "x [m]", "y": "y [m]", "z": "z [m]", "yaw": "yaw [deg]"}


def _axis_values(region, k: int) -> np.ndarray:
    v = region.axis_values(k)
    return np.degrees(v) if AXES[k] == "yaw" else v


def _frame_value(frame, k: int) -> float:
    return float(frame.translation[k]) if k < 3 else math.degrees(float(frame.rpy[2]))


def placement_png(advice, x_axis: str = "x", y_axis: str = "z") -> bytes:
    """Heat map of the placement objective over axes `x_axis`, `y_axis` (of AXES)."""
    i, j = AXES.index(x_axis), AXES.index(y_axis)
    grid = np.asarray(advice.objective_grid, dtype=float)
    other = tuple(k for k in range(4) if k not in (i, j))
    best = np.min(grid, axis=other)  # axes (min(i, j), max(i, j))
    if i == j:
        raise InvalidParameterError(f"the picture's two axes must differ, got {x_axis!r} twice",
                                    [{"field": "y_axis", "value": y_axis}])
    if i > j:
        best = best.T
    masked = np.ma.masked_invalid(np.where(np.isfinite(best), best, np.nan))
    fig = Figure(figsize=(7.0, 5.5))
    ax = fig.add_subplot()
    ax.set_facecolor("0.8")
    xs, ys = _axis_values(advice.region, i), _axis_values(advice.region, j)
    mesh = ax.pcolormesh(xs, ys, masked.T, shading="nearest", cmap="viridis_r")
    fig.colorbar(mesh, ax=ax, label="screening objective J (map; cycle without the firing "
                                    "waits)")
    b = advice.best.frame
    ax.plot(_frame_value(b, i), _frame_value(b, j), marker="*", color="red", markersize=16,
            markeredgecolor="white", linestyle="none",
            label=f"best (confirmed J = {advice.best.objective:.3f})")
    c = advice.current.frame
    ax.plot(_frame_value(c, i), _frame_value(c, j), marker="o", color="white",
            markeredgecolor="black", linestyle="none",
            label=f"pattern's frame (confirmed J = {advice.current.objective:.3f}, "
                  f"{advice.current.n_unreachable} unreachable)")
    ax.set_xlabel(AXIS_LABELS[x_axis])
    ax.set_ylabel(AXIS_LABELS[y_axis])
    ax.set_title(f"placement: {advice.n_candidates} frames x {advice.n_holes} holes "
                 f"({advice.screening} screening); best over the other axes; grey: unreachable "
                 "holes", fontsize=8)
    ax.legend(loc="best", fontsize=7)
    return _png(fig)


def blow_rate_png(advice) -> bytes:
    """Peak tip deflection [mm] against the blow rate [Hz]."""
    fig = Figure(figsize=(7.5, 4.8))
    ax = fig.add_subplot()
    r = advice.rates_hz
    ax.plot(r, advice.worst_m * 1e3, color="black", lw=2, label="pattern's worst")
    for i in advice.worst_holes:
        ax.plot(r, advice.peaks_m[:, i] * 1e3, lw=1, label=advice.hole_ids[i])
    ax.axvline(advice.requested_hz, color="tab:red", ls="--",
               label=f"requested {advice.requested_hz:g} Hz")
    ax.axvline(advice.best_hz, color="tab:green", ls="--",
               label=f"best {advice.best_hz:.2f} Hz ({advice.best_worst_m * 1e3:.3f} mm)")
    ax.set_xlabel("blow rate [Hz]")
    ax.set_ylabel("peak tip deflection [mm]")
    ax.set_title("peak tip deflection against the blow rate (exact response)", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    return _png(fig)


def region_png(region, y_value: float = 0.0, z_value: float = 0.0) -> bytes:
    """The suitable region: an x-z section (at y) and an x-y section (at z), by class."""
    cmap = ListedColormap([CLASS_COLOURS[c] for c in CLASSES])
    fig = Figure(figsize=(9.0, 5.5))
    fig.subplots_adjust(bottom=0.17, wspace=0.3)
    for k, (axis, value, other) in enumerate((("y", y_value, "z"), ("z", z_value, "y"))):
        ax = fig.add_subplot(1, 2, k + 1)
        h, v, cls, at = region.section(axis, value)
        ax.pcolormesh(h, v, cls.T, shading="nearest", cmap=cmap, vmin=-0.5, vmax=3.5)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel(f"{other} [m]")
        ax.set_title(f"x-{other} section at {axis} = {at:.2f} m", fontsize=9)
    handles = [Patch(color=CLASS_COLOURS[c], label=c) for c in CLASSES]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8)
    fig.suptitle("suitable region of the front workspace (base frame; default gun pushing "
                 "along +x; best branch)", fontsize=9)
    return _png(fig)
