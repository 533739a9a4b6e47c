"""PNG pictures of core results (matplotlib, Agg, no pyplot state): the only place that draws.

Functions take core objects, convert units for display and return PNG bytes; they compute
nothing of their own.

- `map_slice_png`: one field of the vibration map at a fixed theta1 (the paper's Figs. 15-19);
- a plan's pictures (GET /v1/plans/{id}/plot.png): `order_png`, the riveting order over the
  panel with holes coloured by class; `torques_png`, the paper's Figs. 7-10 along the plan (tau
  without impact M qdd + H + G, G alone, the impact torque J^T F, their sum, per joint);
  `deflection_png`, Figs. 11-12, the joints' deflection along the plan. Long plans are drawn
  from a min/max envelope per horizontal pixel, so every impact spike still shows.
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dynamics.vibration_map import VibrationMap
from planner.trajectory import Trajectory

# display units: SI unit of a field -> (factor, display unit)
DISPLAY_UNITS = {"m": (1e3, "mm"), "rad": (1e3, "mrad"), "Hz": (1.0, "Hz")}


def gun_label(gun) -> str:
    """'1300 N along (1, 0, 0), 20 blows at 30 Hz, 2 ms pulses, zeta 0.02'."""
    d = ", ".join(f"{x:g}" for x in np.round(gun.push_direction(), 3) + 0.0)
    return (
        f"{gun.force_n:g} N along ({d}), {gun.blows} blows at {gun.frequency_hz:g} Hz, "
        f"{gun.pulse_width_s * 1e3:g} ms pulses, zeta {gun.damping_ratio:g}"
    )


def map_slice_png(vmap: VibrationMap, theta1_deg: float, quantity: str) -> bytes:
    """Heat map of one map field at theta1 over theta2 (x) and theta3 (y), as PNG bytes.

    vmap : VibrationMap; theta1_deg : float, [deg]; quantity : a name of
    dynamics.vibration_map.FIELDS (peak_tip_deflection, peak_deflection_j1..3, frequency_1..3)
    """
    sl = vmap.slice(math.radians(theta1_deg), quantity)
    factor, unit = DISPLAY_UNITS.get(sl.unit, (1.0, sl.unit))
    step2, step3 = vmap.grid.step_deg[1], vmap.grid.step_deg[2]
    x = np.append(np.degrees(sl.theta2), 360.0) - step2 / 2  # cell edges, centred on the grid
    y = np.append(np.degrees(sl.theta3), 360.0) - step3 / 2
    fig = Figure(figsize=(7.6, 6.2), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    values = sl.values.T * factor  # rows theta3, columns theta2
    stats = vmap.statistics((90.0, 99.0))
    large = stats.value(quantity, 90.0) * factor
    if sl.unit == "Hz":  # frequencies: the slice's own range
        mesh = ax.pcolormesh(x, y, values, cmap="viridis", shading="flat")
        bar = fig.colorbar(mesh, ax=ax)
    else:  # peaks: one scale for every slice of the map, 0 to its 99th percentile
        top = stats.value(quantity, 99.0) * factor
        mesh = ax.pcolormesh(
            x, y, values, cmap="viridis", shading="flat", vmin=0.0, vmax=top if top > 0 else None
        )
        bar = fig.colorbar(mesh, ax=ax, extend="max")
        if values.min() < large < values.max():
            centres2, centres3 = np.degrees(sl.theta2), np.degrees(sl.theta3)
            ax.contour(centres2, centres3, values, levels=[large], colors="white", linewidths=0.9)
        bar.ax.axhline(large, color="white", linewidth=1.2)
        fig.text(
            0.01,
            0.01,
            f"white: the map-wide 90th percentile ({large:.3g} {unit}); "
            "colour scale to the map-wide 99th",
            fontsize=8,
        )
    bar.set_label(f"{sl.label} [{unit}]")
    ax.set_xlabel("θ2 [deg]")
    ax.set_ylabel("θ3 [deg]")
    ticks = np.arange(0, 361, 60)
    ax.set_xticks(ticks)
    ax.set_yticks(ticks)
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    ax.set_aspect("equal")
    ax.set_title(
        f"{sl.label.capitalize()} at θ1 = {theta1_deg:g}°, {vmap.robot.name}\n"
        f"gun: {gun_label(vmap.gun)}",
        fontsize=9,
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


# -- a plan's pictures -------------------------------------------------------------------------
def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


PLAN_PLOT_KINDS = ("order", "torques", "deflection")
CLASS_COLOURS = {"suitable": "tab:green", "marginal": "tab:orange",
                 "unsuitable": "tab:red", "unreachable": "tab:gray"}
JOINT_COLOURS = ("tab:blue", "tab:orange", "tab:green")
ENVELOPE_BUCKETS = 1500


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = ENVELOPE_BUCKETS):
    """(t, y) reduced to the min and max of each of `buckets` equal index ranges, in time
    order; short series unchanged. y: shape (n,) -> (m,)."""
    n = t.size
    if n <= 2 * buckets:
        return t, y
    edges = np.linspace(0, n, buckets + 1).astype(int)
    ts, ys = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        seg = y[a:b]
        i, j = sorted((int(np.argmin(seg)), int(np.argmax(seg))))
        ts += [t[a + i], t[a + j]]
        ys += [seg[i], seg[j]]
    return np.array(ts), np.array(ys)


def _rivet_spans(traj: Trajectory) -> list[tuple[float, float]]:
    rivet = np.asarray(traj.phase) == "rivet"
    d = np.diff(np.concatenate([[0], rivet.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return [(float(traj.t[a]), float(traj.t[b])) for a, b in zip(starts, stops, strict=True)]


def _joint_axes(ax, traj: Trajectory, values: np.ndarray, scale: float = 1.0) -> None:
    for j in range(values.shape[1]):
        tt, yy = envelope(traj.t, values[:, j] * scale)
        ax.plot(tt, yy, lw=0.7, color=JOINT_COLOURS[j % 3], label=traj.joint_names[j])
    ax.grid(True, alpha=0.3)


def torques_png(traj: Trajectory, result: dict) -> bytes:
    """Figs. 7-10: four panels, each with joints 1..3 over the plan's time [N m]."""
    fig = Figure(figsize=(11, 10), layout="constrained")
    panels = (("tau_rigid", "τ without impact: M q̈ + H + G"), ("tau_gravity", "G alone"),
              ("tau_impact", "impact torque Jᵀ e F"), ("tau_total", "total torque"))
    axes = fig.subplots(len(panels), 1, sharex=True)
    for ax, (name, title) in zip(axes, panels, strict=True):
        _joint_axes(ax, traj, getattr(traj, name))
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("torque [N·m]")
    axes[0].legend(loc="upper right", ncols=3, fontsize=8)
    axes[-1].set_xlabel("time [s]")
    n = len(result.get("order", []))
    fig.suptitle(f"Joint torques along the plan ({n} holes, {traj.t[-1]:.1f} s)")
    return _png(fig)


def deflection_png(traj: Trajectory, result: dict) -> bytes:
    """Figs. 11-12: each joint's deflection over the plan's time [mrad]; dwells shaded."""
    fig = Figure(figsize=(11, 8), layout="constrained")
    axes = fig.subplots(traj.deflection.shape[1], 1, sharex=True)
    spans = _rivet_spans(traj)
    for j, ax in enumerate(axes):
        tt, yy = envelope(traj.t, traj.deflection[:, j] * 1e3)
        ax.plot(tt, yy, lw=0.7, color=JOINT_COLOURS[j % 3])
        for a, b in spans:
            ax.axvspan(a, b, color="0.9", lw=0)
        ax.set_ylabel(f"δ{j + 1} [mrad]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s] (shaded: at a hole, settling then riveting)")
    peak = result.get("summary", {}).get("max_tip_deflection_m")
    extra = f", peak tip deflection {peak * 1e3:.3f} mm" if isinstance(peak, float) else ""
    fig.suptitle(f"Joint deflection along the plan{extra}")
    return _png(fig)


def _view(pos: np.ndarray, core: np.ndarray):
    """The two panel axes the `core` holes spread most along, and limits that frame them."""
    ax_x, ax_y = sorted(int(i) for i in np.argsort(np.ptp(core, axis=0))[-2:])
    lo, hi = core[:, [ax_x, ax_y]].min(axis=0), core[:, [ax_x, ax_y]].max(axis=0)
    pad = 0.08 * max(float(np.max(hi - lo)), 0.05)
    lo, hi = lo - pad, hi + pad
    inside = np.all((pos[:, [ax_x, ax_y]] >= lo) & (pos[:, [ax_x, ax_y]] <= hi), axis=1)
    return ax_x, ax_y, lo, hi, int((~inside).sum())


def order_png(request: dict, result: dict) -> bytes:
    """The holes over the panel (panel frame, the two axes the planned holes spread most
    along), the riveting order as a path, colours by class, rejected holes as crosses; holes
    far outside the planned ones (unreachable) are counted, not drawn to scale."""
    holes = request["holes"]
    pos = np.array([h["position"] for h in holes], dtype=float).reshape(len(holes), 3)
    cls = {h["id"]: h["class"] for h in result.get("holes", [])}
    rejected = {r["id"]: r["class"] for r in result.get("rejected", [])}
    framed = np.array([h["id"] in cls or rejected.get(h["id"]) not in (None, "unreachable")
                       for h in holes])
    ax_x, ax_y, lo, hi, outside = _view(pos, pos[framed] if framed.any() else pos)
    where = {h["id"]: pos[i, [ax_x, ax_y]] for i, h in enumerate(holes)}
    fig = Figure(figsize=(9, 8), layout="constrained")
    ax = fig.subplots()
    order = [i for i in result.get("order", []) if i in where]
    if order:
        path = np.array([where[i] for i in order])
        ax.plot(path[:, 0], path[:, 1], "-", color="0.55", lw=0.8, zorder=1)
        ax.plot(*path[0], marker="*", ms=16, color="k", zorder=3, linestyle="none",
                label="first hole")
    for name, colour in CLASS_COLOURS.items():
        ok = [where[i] for i, c in cls.items() if c == name and i in where]
        bad = [where[i] for i, c in rejected.items() if c == name and i in where]
        if ok:
            p = np.array(ok)
            ax.scatter(p[:, 0], p[:, 1], s=22, color=colour, zorder=2, label=name)
        if bad:
            p = np.array(bad)
            ax.scatter(p[:, 0], p[:, 1], s=30, marker="x", color=colour, zorder=2,
                       label=f"{name} (rejected)")
    axis = "xyz"
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel(f"{axis[ax_x]} (panel frame) [m]")
    ax.set_ylabel(f"{axis[ax_y]} (panel frame) [m]")
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    summary = result.get("summary") or {}
    note = f"; {outside} holes outside the view" if outside else ""
    ax.set_title(f"Riveting order: {len(order)} holes planned, {len(rejected)} rejected, "
                 f"cycle {summary.get('cycle_time_s', float('nan')):.1f} s{note}")
    return _png(fig)
