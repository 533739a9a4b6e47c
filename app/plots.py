"""PNG pictures of core results (matplotlib, Agg, no pyplot state): the only place that draws.

Functions take core objects, convert units for display and return PNG bytes; they compute
nothing of their own.
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dynamics.vibration_map import VibrationMap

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
