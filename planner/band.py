"""A plan under models other than the one it was planned in: an uncertainty band of the arm's
stiffness and damping, its corner models and random draws, and the replay of a plan's fixed
motion through any of them.

A real cell's modes differ from the model's, and cancelling vibration depends on phase. The
replay carries (d, d') leg to leg exactly as the plan does (`planner.plan`), but with each
model's own modes along every move (`dynamics.propagation`) and each model's own ringing of the
blows. Two firing rules:
- planned: the gun fires when the plan said; the replay reports each model's tip envelope then;
- gated: each hole fires when the envelope has decayed below the tolerance (a sensor-gated
  cell, or the band's worst case when the models are its `Band.firing_models`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from itertools import product
from typing import ClassVar

import numpy as np

from dynamics.errors import InvalidParameterError
from dynamics.modal import generalized_modes
from dynamics.propagation import final_states_over_models
from dynamics.response import TargetModes, impact_end_state, residual_from_state
from dynamics.rigid_body import mass_and_jacobian
from dynamics.robot import RobotModel


@dataclass(frozen=True)
class Band:
    """Stiffness within (1 +- stiffness_rel) of the model's, per joint and independently, and
    a modal damping ratio in [zeta_min, zeta_max]. stiffness_rel : float, or one per joint
    (3,) (an identification's intervals, `dynamics.identify`)."""

    stiffness_rel: float | tuple[float, float, float] = 0.05
    zeta_min: float = 0.015
    zeta_max: float = 0.03
    OCP_CORNERS: ClassVar[tuple[int, ...]] = (1, 8)  # `ocp_models` among `corners`
    OCP_MODELS: ClassVar[int] = len(OCP_CORNERS)

    def __post_init__(self):
        rel = np.asarray(self.stiffness_rel, dtype=float)
        if rel.ndim == 1:
            object.__setattr__(self, "stiffness_rel", tuple(float(v) for v in rel))
        if rel.shape not in ((), (3,)) or not (
                np.all(np.isfinite(rel)) and np.all(rel >= 0.0) and np.all(rel < 0.9)):
            raise InvalidParameterError(
                f"robust.stiffness_rel must be in [0, 0.9), got {self.stiffness_rel!r}",
                [{"field": "robust.stiffness_rel", "value": self.stiffness_rel}])
        if not (0.0 <= self.zeta_min <= self.zeta_max < 1.0):
            raise InvalidParameterError(
                f"robust needs 0 <= zeta_min <= zeta_max < 1, got {self.zeta_min!r}, "
                f"{self.zeta_max!r}",
                [{"field": "robust.zeta_min", "value": self.zeta_min},
                 {"field": "robust.zeta_max", "value": self.zeta_max}])

    @classmethod
    def from_identification(cls, band: dict) -> Band:
        """The band of a robot file's identification (`dynamics.robot_file.RobotFile.band`):
        its per-joint stiffness intervals and its damping interval."""
        low, high = band["damping_ratio"]
        return cls(tuple(band["stiffness_rel"]), float(low), float(high))

    def corners(self, robot: RobotModel, zeta: float) -> tuple[np.ndarray, np.ndarray]:
        """The nominal model and the band's 16 corners: (zetas (17,), stiffnesses (17, 3))."""
        signs = np.array(list(product((-1.0, 1.0), repeat=3)))
        stiff = robot.stiffness * (1.0 + np.asarray(self.stiffness_rel) * signs)
        zetas = [zeta] + [self.zeta_min] * 8 + [self.zeta_max] * 8
        return np.array(zetas), np.vstack([robot.stiffness, stiff, stiff])

    def firing_models(self, robot: RobotModel, zeta: float) -> tuple[np.ndarray, np.ndarray]:
        """The models whose worst case the firing rule takes: `corners` (first, in their
        order), then at the band's lowest damping the stiffness band's face centres, edge
        midpoints and centre (the 3^3 grid of -1, 0, +1 per joint, less its corners):
        (zetas (36,), stiffnesses (36, 3)). The corners alone do not bound the band: at low
        damping the phase of a cancellation leaves more inside the stiffness band than at
        its corners (bench/robust.py's robust flat plan fired 4.97 % of its firings above the
        tolerance over 200 draws with the corners' rule, its ten worst draws at zeta < 0.0165;
        0.13 % with these models, the cycle 330.0 -> 350.1 s)."""
        zetas, stiff = self.corners(robot, zeta)
        signs = np.array([s for s in product((-1.0, 0.0, 1.0), repeat=3) if 0.0 in s])
        inner = robot.stiffness * (1.0 + np.asarray(self.stiffness_rel) * signs)
        return (np.r_[zetas, np.full(len(inner), self.zeta_min)], np.vstack([stiff, inner]))

    def ocp_models(self, robot: RobotModel) -> tuple[np.ndarray, np.ndarray]:
        """The models a robust OCP bounds the arrival residual in besides the nominal one, at
        the band's lowest damping (the slowest decay, the largest ringing): every stiffness at
        its low end, and every one at its high end, i.e. `corners` 1 and 8: (zetas (2,),
        stiffnesses (2, 3)). Both move every natural frequency the most, so the phase of
        each mode's cancellation is bounded at the band's edges; the firing rule checks
        `firing_models`, bench/robust.py draws models inside the band. All
        8 stiffness corners tried: 3x the solve time (1.4 s median over 40 moves of
        bench/ready_to_fire.py) for no shorter ready-to-fire at +-5 % (0.37 s against 0.34 s).
        """
        zetas, stiff = self.corners(robot, self.zeta_min)
        pick = list(self.ocp_indices)
        return zetas[pick], stiff[pick]

    @property
    def ocp_indices(self) -> tuple[int, ...]:
        """Where `ocp_models` sit among `corners` (index 0 there is the nominal model)."""
        return self.OCP_CORNERS

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def draws(self, robot: RobotModel, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """n models drawn uniformly from the band: (zetas (n,), stiffnesses (n, 3))."""
        rng = np.random.default_rng(seed)
        rel = np.broadcast_to(np.asarray(self.stiffness_rel, dtype=float), (3,))
        stiff = robot.stiffness * (1.0 + rng.uniform(-rel, rel, size=(n, 3)))
        return rng.uniform(self.zeta_min, self.zeta_max, size=n), stiff


@dataclass(frozen=True)
class Replay:
    """A plan's fixed motion under K models.

    envelope_at_fire : (holes, K) [m] -- tip envelope at each hole's first blow
    settle_s : (holes,) [s] -- the waits the replay used (given, or gated)
    cycle_s : float [s] -- the plan's cycle with those waits
    departures : (holes, K, 6) [rad, rad/s] -- the state each model departs hole k's leg in
        (the leg that arrives at hole k)
    """

    envelope_at_fire: np.ndarray
    settle_s: np.ndarray
    cycle_s: float
    departures: np.ndarray | None = None


def _target_models(robot, q, zetas, stiffnesses) -> list[TargetModes]:
    mass, jac = mass_and_jacobian(robot, np.asarray(q)[None])
    out = []
    for k in stiffnesses:
        m = generalized_modes(mass, k)
        out.append(TargetModes(m.omega[0], m.shapes[0], mass[0], jac[0]))
    return out


def replay(robot: RobotModel, moves, configs, directions, gun, zetas, stiffnesses,
           tolerance_m: float, settle_s=None) -> Replay:
    """Carry the plan's vibration through K models (zetas (K,), stiffnesses (K, 3)).

    moves : the plan's Moves in order (one per hole, then any way back); configs (holes, 3)
    [rad] and directions (holes, 3) the poses and gun directions riveted at; settle_s (holes,)
    [s] the waits before each first blow, or None: each hole waits until every model's
    envelope is below tolerance_m (with `Band.firing_models`: the band's worst-case firing
    rule)."""
    zetas = np.asarray(zetas, dtype=float)
    stiffnesses = np.asarray(stiffnesses, dtype=float)
    n_models, n_holes = zetas.size, len(configs)
    ringing = []
    for z, k in zip(zetas, stiffnesses, strict=True):
        d, dd = impact_end_state(replace(robot, stiffness=k), np.asarray(configs),
                                 replace(gun, damping_ratio=float(z)), np.asarray(directions))
        ringing.append(np.hstack([d, dd]))
    ringing = np.stack(ringing, axis=1)  # (holes, K, 6)
    x = np.zeros((n_models, 6))
    env = np.zeros((n_holes, n_models))
    waits = np.zeros(n_holes)
    departures = np.zeros((n_holes, n_models, 6))
    cycle = 0.0
    for h, move in enumerate(moves[:n_holes]):
        departures[h] = x
        x = final_states_over_models(robot, zetas, stiffnesses, move.profile, x)
        cycle += move.duration
        tms = _target_models(robot, configs[h], zetas, stiffnesses)
        arrivals = [residual_from_state(tm, float(z), tm.participation @ xi[:3],
                                        tm.participation @ xi[3:])
                    for tm, z, xi in zip(tms, zetas, x, strict=True)]
        if settle_s is None:
            wait = max(a.settle_time(tolerance_m) for a in arrivals)
            if not math.isfinite(wait):
                raise InvalidParameterError(
                    "a model of the band never settles (zero damping)",
                    [{"field": "robust.zeta_min", "value": float(zetas.min())}])
        else:
            wait = float(settle_s[h])
        waits[h] = wait
        env[h] = [float(a.envelope(wait)) for a in arrivals]
        dwell = wait + gun.duration_s
        cycle += dwell
        for i, (a, z) in enumerate(zip(arrivals, zetas, strict=True)):
            sigma, wd = z * a.omega, a.omega * math.sqrt(1 - z**2)
            decay = np.exp(-sigma * dwell)
            c, s = np.cos(wd * dwell), np.sin(wd * dwell)
            eta = decay * (a.eta * c + (a.eta_dot + sigma * a.eta) / wd * s)
            eta_d = decay * (a.eta_dot * c - (a.omega**2 * a.eta + sigma * a.eta_dot) / wd * s)
            x[i] = np.r_[tms[i].shapes @ eta, tms[i].shapes @ eta_d] + ringing[h, i]
    for move in moves[n_holes:]:
        cycle += move.duration
    return Replay(env, waits, cycle, departures)
