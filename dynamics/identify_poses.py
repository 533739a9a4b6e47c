"""The poses and excitation to identify the arm with, and how well they separate the parameters.

ACCEPTANCE_POSES were chosen (a greedy D-optimal search over a 10 deg grid of q2, q3) so that
at every pose the three modes are at least 30 % apart (no crossing within +-25 % stiffness
error) and between 8 and 150 Hz, every mode shows in the tip acceleration for the gun direction
DIRECTION (each at least 20 % of the strongest, ranked by that margin), no two poses share their
frequencies, and together the sensitivities d ln f / d ln K are well conditioned
(`pose_conditioning`: 1.12, 10.0 with a tool mass). q1 = 65 deg turns the arm out of the gun's
plane, so that the joint-1 mode is excited.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dynamics.identify import with_tool_mass
from dynamics.impact import Gun
from dynamics.modal import modal_analysis
from dynamics.ring_down import Excitation, RingDownRecord, simulate_record
from dynamics.robot import RobotModel

ACCEPTANCE_POSES_DEG = (
    (65.0, -30.0, -60.0),
    (65.0, -40.0, -50.0),
    (65.0, -20.0, -70.0),
    (65.0, -20.0, -80.0),
    (65.0, -60.0, 140.0),
    (65.0, -30.0, -70.0),
    (65.0, 130.0, -40.0),
    (65.0, 110.0, 120.0),
)
ACCEPTANCE_POSES = np.deg2rad(np.array(ACCEPTANCE_POSES_DEG))
DIRECTION = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)


def acceptance_records(robot: RobotModel, zeta: float, rng=None, *, snr_db: float = 30.0,
                       sample_rate_hz: float = 1000.0, duration_s: float = 2.0,
                       poses=None, kind: str = "blows") -> list[RingDownRecord]:
    """Records of `robot` (the truth) at the acceptance poses: the gun's blows (or a tap)."""
    rng = np.random.default_rng(rng)
    poses = ACCEPTANCE_POSES if poses is None else np.asarray(poses, dtype=float)
    ex = Excitation(kind=kind, time_s=0.0, gun=Gun(), direction=DIRECTION)
    return [simulate_record(robot, q, zeta, name=f"pose{i + 1}", excitation=ex,
                            sample_rate_hz=sample_rate_hz, duration_s=duration_s,
                            snr_db=snr_db, rng=rng)
            for i, q in enumerate(poses)]


def sensitivity(robot: RobotModel, poses, with_tool: bool = False, step: float = 1e-4):
    """d ln f / d (ln K1, ln K2, ln K3[, m_tool/kg]) stacked over poses: (3 n, 3 or 4)."""
    poses = np.asarray(poses, dtype=float)
    f0 = np.log(modal_analysis(robot, poses).frequencies_hz)
    cols = []
    for j in range(3):
        k = np.array(robot.stiffness)
        k[j] *= np.exp(step)
        cols.append((np.log(modal_analysis(replace(robot, stiffness=k),
                                           poses).frequencies_hz) - f0).ravel() / step)
    if with_tool:
        cols.append((np.log(modal_analysis(with_tool_mass(robot, step),
                                           poses).frequencies_hz) - f0).ravel() / step)
    return np.stack(cols, axis=1)


def pose_conditioning(robot: RobotModel, poses=None) -> dict[str, float]:
    """Condition numbers of the column-scaled frequency sensitivities at `poses`."""
    poses = ACCEPTANCE_POSES if poses is None else poses
    out = {}
    for name, tool in (("stiffness", False), ("with_tool_mass", True)):
        s = sensitivity(robot, poses, tool)
        out[name] = float(np.linalg.cond(s / np.linalg.norm(s, axis=0)))
    return out
