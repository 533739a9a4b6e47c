"""Writes the example hole patterns (run from the repo root: python examples/make_examples.py).

flat_panel.json: a flat skin panel 0.82 m in front of the robot, facing it (the gun pushes
along base +x), with rivet rows at 25 mm pitch along four stringers and across three frames.
It is wider than the arm's reach at its corners, so the far corner holes come back
unreachable. curved_panel.json: a fuselage-like skin section (radius 1.0 m, axis horizontal)
rising in front of the shoulder, rows along stringers and frames at 25 mm pitch; its normals
turn with the curvature (from horizontal to 41 degrees downward), so the push direction changes
from hole to hole, and its top rows lie where the arm rivets badly or not at all.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

PITCH = 0.025  # [m]
HERE = Path(__file__).resolve().parent


def _rows(stringers_u, frames_v, u_span, v_span):
    """Panel-plane (u, v) of rivets along stringers (u fixed) and frames (v fixed), no repeats."""
    pts = {}
    for u in stringers_u:
        for v in np.arange(v_span[0], v_span[1] + 1e-9, PITCH):
            pts[(round(u, 4), round(v, 4))] = f"s{stringers_u.index(u) + 1}"
    for v in frames_v:
        for u in np.arange(u_span[0], u_span[1] + 1e-9, PITCH):
            pts.setdefault((round(u, 4), round(v, 4)), f"f{frames_v.index(v) + 1}")
    return sorted(pts.items(), key=lambda kv: (kv[0][0], kv[0][1]))


def flat_panel() -> dict:
    holes = []
    for k, ((u, v), row) in enumerate(
        _rows([-0.225, -0.075, 0.075, 0.225], [-0.3, 0.0, 0.3], (-0.3, 0.3), (-0.55, 0.55))
    ):
        holes.append({"id": f"{row}-{k:03d}", "position": [u, v, 0.0], "normal": [0.0, 0.0, 1.0]})
    # panel frame: origin 0.8 m ahead of the shoulder, panel z (the push direction) along base +x
    frame = {"translation": [0.82, 0.0, 0.0], "rpy": [0.0, math.pi / 2, 0.0]}
    return {"holes": holes, "frame": frame}


def curved_panel(radius: float = 1.0) -> dict:
    holes = []
    stringers_phi = [0.15, 0.0, -0.15, -0.3, -0.45, -0.6, -0.72]  # [rad] about the axis
    frames_v = [-0.2, 0.15]
    pts = {}
    for i, phi in enumerate(stringers_phi):
        for v in np.arange(-0.35, 0.35 + 1e-9, PITCH):
            pts[(round(phi, 5), round(v, 4))] = f"s{i + 1}"
    for j, v in enumerate(frames_v):
        dphi = PITCH / radius
        for phi in np.arange(-0.72, 0.15 + 1e-9, dphi):
            pts.setdefault((round(phi, 5), round(v, 4)), f"f{j + 1}")
    for k, ((phi, v), row) in enumerate(sorted(pts.items())):
        pos = [radius * math.sin(phi), v, radius * (1 - math.cos(phi))]
        normal = [-math.sin(phi), 0.0, math.cos(phi)]
        holes.append({"id": f"{row}-{k:03d}", "position": pos, "normal": normal})
    # the section's lowest row 0.55 m ahead of and 0.15 m below the shoulder, its axis along
    # base y; the skin rises toward the robot's reach limit, the normals tilting downward
    frame = {"translation": [0.55, 0.0, -0.15], "rpy": [0.0, math.pi / 2, 0.0]}
    return {"holes": holes, "frame": frame}


def main() -> None:
    for name, obj in (("flat_panel", flat_panel()), ("curved_panel", curved_panel())):
        path = HERE / f"{name}.json"
        path.write_text(json.dumps(obj, indent=1) + "\n")
        print(f"{path.name}: {len(obj['holes'])} holes")


if __name__ == "__main__":
    main()
