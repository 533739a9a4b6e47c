"""The vibration a plan carries from leg to leg, under the model of record.

Each hole's blow train leaves the arm ringing (`blow_ringing`); the next leg departs in that
ringing plus what is left, after the firing wait and the blows, of the arm's arrival state
(`departure`). `settle_chain` carries the true states over a plan's moves and gives each hole
its firing wait; `Replanner` does the same leg by leg as the moves come in, and asks for a leg
again from the state it truly departs in when that makes the arm wait longer than planned.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from dynamics.response import free_vibration, impact_end_state
from planner.errors import InfeasibleMotionError
from planner.motion.request import MoveRequest

REPLAN_ABOVE_S = 0.01  # [s] a leg is planned again when its true departure makes the arm wait
# longer than planned by more than this


def blow_ringing(robot, seq, configs, gun) -> np.ndarray:
    """The state (d, d') each hole's blow train leaves at its end, from rest: (n, 6)."""
    if not seq:
        return np.zeros((0, 6))
    d, dd = impact_end_state(robot, np.array(configs), gun,
                             np.array([v.push_direction for v in seq]))
    return np.hstack([d, dd])


def band_ringing(robot, seq, configs, gun, band, n_legs) -> list:
    """Per leg, the departure state in each of the band's OCP models (`Band.ocp_models`):
    the ringing of the blows at the hole it leaves, from an arrival at rest, (m, 6); None
    per leg without a band."""
    if band is None:
        return [None] * n_legs
    zetas, stiff = band.ocp_models(robot)
    per_model = [blow_ringing(replace(robot, stiffness=k), seq, configs,
                              replace(gun, damping_ratio=float(z)))
                 for z, k in zip(zetas, stiff, strict=True)]
    states = np.stack(per_model, axis=1) if seq else np.zeros((0, len(zetas), 6))
    out = [np.zeros((len(zetas), 6))] + list(states)
    return out[:n_legs]


def replace_state(request: MoveRequest, state) -> MoveRequest:
    """The same move from another departure state (6,)."""
    return replace(request, current_state=state)


@dataclass(frozen=True)
class SettleChain:
    """The vibration carried over a plan under the model of record.

    departures : per leg, the state (6,) it truly starts in; arrivals : per leg, its Arrival
    from that state; settle_s : per hole, the wait before the first blow [s]
    """

    departures: list
    arrivals: list
    settle_s: list


def departure(arrival, tm, settle: float, ringing, gun) -> np.ndarray:
    """The state (6,) the next leg departs in: the arrival's free decay over the wait and the
    blow train, plus the blows' ringing."""
    zeta = gun.damping_ratio
    sigma, wd = zeta * tm.omega, tm.omega * math.sqrt(1 - zeta**2)
    ex, ev = free_vibration(arrival.eta, arrival.eta_dot, tm.omega, sigma, wd,
                            settle + gun.duration_s)
    return np.r_[tm.shapes @ ex, tm.shapes @ ev] + ringing


def settle_chain(moves, targets, ringing, gun, tolerance, waits=None) -> SettleChain:
    """Carry (d, d') leg to leg: each move's arrival from the state it truly starts in (its
    planned arrival mapped through its transition), the wait until the envelope is below the
    tolerance (or the given waits (holes,) [s]), the dwell's free decay plus the blows'
    ringing."""
    x = np.zeros(6)
    departures, arrivals, settles = [], [], []
    for k, move in enumerate(moves):
        tm = targets[k]
        arrival = move.residual.from_departure(tm, move.request.current_state, x)
        departures.append(x)
        arrivals.append(arrival)
        if k >= len(ringing):  # the way back to the start
            break
        settle = arrival.settle_time(tolerance) if waits is None else float(waits[k])
        if not math.isfinite(settle):
            raise InfeasibleMotionError(
                f"the arm never settles at hole {k} with zero damping",
                [{"hole": k, "residual_tip_m": arrival.tip_amplitude}],
            )
        settles.append(settle)
        x = departure(arrival, tm, settle, ringing[k], gun)
    return SettleChain(departures, arrivals, settles)


class Replanner:
    """The check of `planner.leg_pool.leg_moves` for nominal OCP plans: carries the true
    departure state leg by leg (as `settle_chain`) and asks for a leg again, once, from the
    state it truly departs in when that makes the arm wait more than REPLAN_ABOVE_S longer
    than the leg planned (not after the plan's deadline, `time.monotonic()`: the leg's move
    then stands)."""

    def __init__(self, targets, ringing, gun, tolerance: float, n_holes: int,
                 deadline: float = math.inf):
        self.targets, self.ringing, self.gun = targets, ringing, gun
        self.tolerance, self.n_holes, self.deadline = tolerance, n_holes, deadline
        self.x = np.zeros(6)  # the departure state of the next leg to check
        self.asked: set[int] = set()
        self.replanned = 0
        self.kept = SettleChain([], [], [])  # the accepted legs' chain, as `settle_chain`'s
        self.whole = True  # False once a leg never settles (`settle_chain` then says why)

    def check(self, k: int, move) -> MoveRequest | None:
        tm = self.targets[k]
        arrival = move.residual.from_departure(tm, move.request.current_state, self.x)
        if k >= self.n_holes:  # the way back to the start
            self._keep(arrival)
            return None
        settle = arrival.settle_time(self.tolerance)
        if not math.isfinite(settle):
            self.whole = False
            return None
        late = settle > move.settle_time(self.tolerance) + REPLAN_ABOVE_S
        if late and k not in self.asked and time.monotonic() < self.deadline:
            self.asked.add(k)
            self.replanned += 1
            return replace_state(move.request, self.x)
        self._keep(arrival, settle)
        self.x = departure(arrival, tm, settle, self.ringing[k], self.gun)
        return None

    def _keep(self, arrival, settle: float | None = None) -> None:
        self.kept.departures.append(self.x)
        self.kept.arrivals.append(arrival)
        if settle is not None:
            self.kept.settle_s.append(settle)

    def chain(self, moves) -> SettleChain:
        """`settle_chain` of the moves it accepted: the states it carried (the same
        computation, leg by leg), unless a leg never settles."""
        if self.whole and len(self.kept.arrivals) == len(moves):
            return self.kept
        return settle_chain(moves, self.targets, self.ringing, self.gun, self.tolerance)
