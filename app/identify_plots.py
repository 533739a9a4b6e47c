"""The picture of one ring-down record, in the style of Klipper's resonance report: the power
spectral density of the tool-tip acceleration per axis and summed (log scale, so that weak modes
show), the fitted modes marked (solid, with their frequency and damping ratio) and the model's
modes at the record's pose (dashed). matplotlib, Agg, no pyplot state; it computes nothing of
its own.
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dynamics.modal import modal_analysis
from dynamics.modal_fit import ModalFit, free_decay, spectrum
from dynamics.ring_down import RingDownRecord
from dynamics.robot_file import RobotFile


def record_png(record: RingDownRecord, fit: ModalFit, robot: RobotFile) -> bytes:
    """PNG bytes: the record's spectrum with fitted modes and `robot`'s modes marked."""
    x = free_decay(record)
    rate = record.sample_rate_hz
    fig = Figure(figsize=(9.0, 5.4), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    f, total = spectrum(x, rate, pad=4)
    for j, (name, colour) in enumerate(zip("xyz", ("tab:red", "tab:green", "tab:blue"),
                                           strict=True)):
        _, pj = spectrum(x[:, j:j + 1], rate, pad=4)
        ax.plot(f, pj, color=colour, lw=0.8, alpha=0.8, label=f"{name}")
    ax.plot(f, total, color="black", lw=1.2, label="x + y + z")
    shown = f > 1
    top = float(total[shown].max()) if np.any(shown) else 1.0
    floor = max(float(np.median(total[shown])) / 10 if np.any(shown) else top * 1e-6,
                top * 1e-9)
    for i, (fr, z, sf, sz) in enumerate(zip(fit.frequencies_hz, fit.damping_ratios,
                                            fit.frequency_sigma_hz, fit.damping_sigma,
                                            strict=True)):
        ax.axvline(fr, color="tab:purple", lw=1.4)
        ax.annotate(f"fit {i + 1}: {fr:.3f} ± {sf:.3f} Hz\nζ = {z:.4f} ± {sz:.4f}",
                    (fr, top * 10 ** (-0.8 * i)), xytext=(4, 0), textcoords="offset points",
                    fontsize=8, color="tab:purple", va="top")
    model = modal_analysis(robot.robot, record.q).frequencies_hz
    for i, fr in enumerate(model):
        ax.axvline(fr, color="tab:gray", lw=1.0, ls="--")
        ax.annotate(f"model {i + 1}: {fr:.2f} Hz", (fr, floor * 3), xytext=(4, 0),
                    textcoords="offset points", fontsize=7, color="tab:gray", rotation=90,
                    va="bottom")
    fmax = min(rate / 2, 1.6 * max(float(np.max(fit.frequencies_hz)), float(model.max())))
    ax.set_xlim(0, fmax)
    ax.set_yscale("log")
    ax.set_ylim(floor, top * 3)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of tip acceleration [(m/s²)²/Hz]")
    q = ", ".join(f"{v:.1f}" for v in np.degrees(record.q))
    ax.set_title(f"{record.name}: pose ({q})°, {record.excitation.kind}, "
                 f"{record.duration_s:g} s at {rate:g} Hz, SNR {fit.snr_db:.1f} dB\n"
                 f"model: {robot.robot.name} ({robot.fingerprint}), ζ {robot.damping_ratio:.4f}",
                 fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
