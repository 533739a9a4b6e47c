"""Seeded sample moves of a riveting tour, for the tests and the benchmarks."""

from __future__ import annotations

import numpy as np

from dynamics.impact import Gun
from dynamics.response import impact_end_state
from dynamics.robot import RobotModel
from planner.motion.request import MoveRequest


def ringing_hops(robot: RobotModel, n: int, seed: int) -> list[MoveRequest]:
    """n seeded 20-60 mm hops (every joint by up to 0.06 rad) in front of the robot, each
    starting in the ringing a rivet's 20 blows left at its start pose (a random gun
    direction)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        qa = rng.uniform([-1.0, -1.0, 0.6], [1.0, -0.3, 1.6])
        qb = qa + rng.uniform(-0.06, 0.06, 3)
        e = rng.normal(size=3)
        e /= np.linalg.norm(e)
        d, dd = impact_end_state(robot, qa[None], Gun(direction=e), e)
        out.append(MoveRequest(robot, qa, qb, current_state=np.r_[d[0], dd[0]]))
    return out
