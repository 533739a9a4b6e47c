"""Per-hole verdicts: every IK branch, its riveting response, the branch to use, the class.

For each hole: all four IK branches (dynamics.kinematics.ik_all); a branch is usable when it is
inside the reach, inside the joint range and the hole is outside the dead zone near the
joint-1 axis. The vibration map screens the usable branches where it applies (same robot and
gun, horizontal push direction: the map's search turns e about the joint-1 axis with q1), and
the exact response (dynamics.response.impact_response) decides among the rest: the branch with
the least peak tip deflection is used, and every verdict reports exact values.

Classes by the peak tip deflection at the chosen branch (thresholds `Thresholds`):
suitable <= suitable_max_m < marginal <= unsuitable_above_m < unsuitable.
Branch alternatives: branches of the same class whose peak tip deflection is within
`branch_tolerance` (relative) of the best are offered to the ordering, which picks among them
the one that shortens the route (planner.ordering).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from dynamics.impact import Gun
from dynamics.kinematics import BRANCHES, ik_all
from dynamics.response import impact_response
from dynamics.robot import RobotModel
from planner.errors import InvalidParameterError
from planner.pattern import HolePattern

logger = logging.getLogger(__name__)

CLASSES = ("suitable", "marginal", "unsuitable", "unreachable")

# Thresholds on the peak tip deflection [m], from the shipped 10-degree map's statistics
# (tests/planner/test_suitability.py checks them against it): suitable up to the map's median,
# unsuitable above its 90th percentile -- the paper's "large response" regions, the same cut
# `rivetplan map findings` counts -- and marginal in between.
SUITABLE_MAX_M = 1.1e-3
UNSUITABLE_ABOVE_M = 2.1e-3
DEAD_ZONE_M = 0.05  # [m] holes closer to the joint-1 axis make q1 race: refused
BRANCH_TOLERANCE = 0.05
SCREEN_MARGIN = 0.5  # the map prunes a branch only when it is this much worse than the best


@dataclass(frozen=True)
class Thresholds:
    """Class thresholds on the peak tip deflection, [m], and the near-equal branch rule."""

    suitable_max_m: float = SUITABLE_MAX_M
    unsuitable_above_m: float = UNSUITABLE_ABOVE_M
    dead_zone_m: float = DEAD_ZONE_M
    branch_tolerance: float = BRANCH_TOLERANCE

    def __post_init__(self):
        vals = (self.suitable_max_m, self.unsuitable_above_m, self.dead_zone_m)
        if not all(math.isfinite(v) and v >= 0 for v in vals) or not (
            0 < self.suitable_max_m <= self.unsuitable_above_m
        ):
            raise InvalidParameterError(
                "thresholds must satisfy 0 < suitable_max_m <= unsuitable_above_m, got "
                f"{self.suitable_max_m!r} and {self.unsuitable_above_m!r}",
                [{"field": "max_tip_deflection_m", "value": self.unsuitable_above_m}],
            )

    def classify(self, peak_tip_m: float) -> str:
        if peak_tip_m <= self.suitable_max_m:
            return "suitable"
        return "marginal" if peak_tip_m <= self.unsuitable_above_m else "unsuitable"


@dataclass(frozen=True)
class HoleVerdict:
    """The verdict on one hole (API.md's HoleVerdict), SI units.

    q : ndarray, shape (3,), [rad] or None -- the branch to use (least vibration)
    peak_deflection_rad : ndarray, shape (3,) or None; peak_tip_deflection_m : float or None
    natural_frequencies_hz : ndarray, shape (3,) or None
    alternatives : tuple of (branch, q) -- near-equal branches, the chosen one first
    position_base : ndarray, shape (3,), [m]; push_direction : ndarray, shape (3,)
    """

    id: str
    index: int
    reachable: bool
    branch: str | None
    q: np.ndarray | None
    peak_deflection_rad: np.ndarray | None
    peak_tip_deflection_m: float | None
    natural_frequencies_hz: np.ndarray | None
    cls: str
    reason: str | None
    position_base: np.ndarray
    push_direction: np.ndarray
    alternatives: tuple[tuple[str, np.ndarray], ...] = field(default=())

    def to_dict(self) -> dict:
        arr = lambda v: None if v is None else np.asarray(v).tolist()  # noqa: E731
        return {
            "id": self.id,
            "reachable": self.reachable,
            "branch": self.branch,
            "q": arr(self.q),
            "peak_deflection_rad": arr(self.peak_deflection_rad),
            "peak_tip_deflection_m": self.peak_tip_deflection_m,
            "natural_frequencies_hz": arr(self.natural_frequencies_hz),
            "class": self.cls,
            "reason": self.reason,
        }


def usable_mask(robot: RobotModel, q, reachable, p, dead_zone_m: float) -> np.ndarray:
    """Which IK branches can rivet: inside the reach and the joint range, outside the dead zone.

    q : ndarray, shape (..., 4, 3), [rad]; reachable : ndarray, shape (..., 4), bool
    p : ndarray, shape (..., 3), [m], base frame -> ndarray, shape (..., 4), bool
    """
    within = (q >= robot.joint_min - 1e-12) & (q <= robot.joint_max + 1e-12)
    dead = np.hypot(p[..., 0], p[..., 1]) < dead_zone_m
    return reachable & within.all(axis=-1) & ~dead[..., None]


def _usable_branches(robot: RobotModel, p: np.ndarray, thresholds: Thresholds):
    """(q (n,4,3), usable (n,4), reason per hole or None)."""
    sol = ik_all(robot, p)
    within = (sol.q >= robot.joint_min - 1e-12) & (sol.q <= robot.joint_max + 1e-12)
    r = np.hypot(p[:, 0], p[:, 1])
    dead = r < thresholds.dead_zone_m
    usable = usable_mask(robot, sol.q, sol.reachable, p, thresholds.dead_zone_m)
    inner, outer = robot.reach
    shoulder_dist = np.hypot(r - robot.lengths[0], p[:, 2])
    reasons: list[str | None] = []
    for i in range(p.shape[0]):
        if usable[i].any():
            reasons.append(None)
        elif not sol.reachable[i].any():
            reasons.append(
                f"beyond the reach: {shoulder_dist[i]:.4f} m from the shoulder, the arm reaches "
                f"[{inner:g}, {outer:g}] m"
            )
        elif dead[i]:
            reasons.append(
                f"inside the dead zone near the joint-1 axis: {r[i]:.4f} m from it "
                f"(minimum {thresholds.dead_zone_m:g} m)"
            )
        else:
            parts = []
            for b in np.flatnonzero(sol.reachable[i]):
                j = int(np.flatnonzero(~within[i, b])[0])
                parts.append(
                    f"{BRANCHES[b]}: q{j + 1} = {math.degrees(sol.q[i, b, j]):.1f} deg outside "
                    f"[{math.degrees(robot.joint_min[j]):.0f}, "
                    f"{math.degrees(robot.joint_max[j]):.0f}] deg"
                )
            reasons.append("every branch breaks a joint limit (" + "; ".join(parts) + ")")
    return sol.q, usable, reasons


def _map_screen(vmap, robot: RobotModel, gun: Gun, q, usable, e) -> np.ndarray:
    """Usable branches the map does not rule out (all of them where the map does not apply)."""
    if vmap is None or not map_applies(vmap, robot, gun):
        return usable
    horizontal = np.abs(e[:, 2]) < 1e-9
    if not horizontal.any():
        return usable
    tip = np.where(usable, map_peak_tip(vmap, q, e), np.inf)
    best = tip.min(axis=1, keepdims=True)
    keep = usable & (tip <= best * (1 + SCREEN_MARGIN))
    return np.where(horizontal[:, None], keep, usable)


def map_peak_tip(vmap, q, e) -> np.ndarray:
    """The map's peak tip deflection of branches q pushed along horizontal directions e.

    The map's pose (q1 - alpha, q2, q3) with its own push direction responds as (q1, q2, q3)
    with e, alpha the angle from the map's direction to e about the joint-1 axis; e must be
    horizontal (|e_z| < 1e-9) and the map must apply (`map_applies`).
    q : ndarray, shape (..., k, 3), [rad]; e : ndarray, shape (..., 3)
    -> ndarray, shape (..., k), [m]
    """
    e_map = vmap.gun.push_direction()
    alpha = np.arctan2(e[..., 1], e[..., 0]) - math.atan2(e_map[1], e_map[0])
    qm = np.array(q, dtype=float)
    qm[..., 0] -= alpha[..., None]
    tip = vmap.lookup_field(qm.reshape(-1, 3), "peak_tip_deflection")
    return tip.reshape(qm.shape[:-1])


def map_applies(vmap, robot: RobotModel, gun: Gun) -> bool:
    """Whether `vmap` was built for `robot`'s dynamics and `gun` (direction aside, horizontal)."""
    g, m = gun.to_dict(), vmap.gun.to_dict()
    g.pop("direction"), m.pop("direction")
    d = vmap.gun.push_direction()
    return vmap.robot.same_dynamics(robot) and g == m and abs(d[2]) < 1e-12


def assess_holes(
    robot: RobotModel, pattern: HolePattern, thresholds: Thresholds | None = None, vmap=None
) -> tuple[HoleVerdict, ...]:
    """Verdicts for every hole of `pattern`, in pattern order (batched over holes).

    vmap : dynamics.vibration_map.VibrationMap or None -- screens branches where it applies
    """
    thresholds = thresholds or Thresholds()
    p = pattern.positions_base()
    e = pattern.push_directions()
    n = p.shape[0]
    q, usable, reasons = _usable_branches(robot, p, thresholds)
    candidates = _map_screen(vmap, robot, pattern.gun, q, usable, e)
    hole_idx, branch_idx = np.nonzero(candidates)
    resp = impact_response(robot, q[hole_idx, branch_idx], pattern.gun, e[hole_idx])
    tip = np.full((n, 4), np.inf)
    tip[hole_idx, branch_idx] = resp.peak_tip_deflection
    rows = {(int(h), int(b)): k for k, (h, b) in enumerate(zip(hole_idx, branch_idx, strict=True))}
    verdicts = []
    ids = pattern.ids  # a property that builds the tuple: once, not once per hole
    for i in range(n):
        hid = ids[i]
        if reasons[i] is not None:
            verdicts.append(
                HoleVerdict(
                    hid,
                    i,
                    False,
                    None,
                    None,
                    None,
                    None,
                    None,
                    "unreachable",
                    reasons[i],
                    p[i],
                    e[i],
                )
            )
            continue
        b = int(np.argmin(tip[i]))
        k = rows[(i, b)]
        best = float(tip[i, b])
        cls = thresholds.classify(best)
        near = [
            j
            for j in np.argsort(tip[i])
            if np.isfinite(tip[i, j])
            and tip[i, j] <= best * (1 + thresholds.branch_tolerance)
            and thresholds.classify(float(tip[i, j])) == cls
        ]
        reason = None
        if cls == "marginal":
            reason = (
                f"peak tip deflection {best * 1e3:.3f} mm is above the suitable limit "
                f"{thresholds.suitable_max_m * 1e3:.3f} mm (branch {BRANCHES[b]})"
            )
        elif cls == "unsuitable":
            reason = (
                f"peak tip deflection {best * 1e3:.3f} mm is above the unsuitable limit "
                f"{thresholds.unsuitable_above_m * 1e3:.3f} mm on its best branch "
                f"{BRANCHES[b]}"
            )
        verdicts.append(
            HoleVerdict(
                id=hid,
                index=i,
                reachable=True,
                branch=BRANCHES[b],
                q=q[i, b].copy(),
                peak_deflection_rad=resp.peak_deflection[k].copy(),
                peak_tip_deflection_m=best,
                natural_frequencies_hz=resp.natural_frequencies_hz[k].copy(),
                cls=cls,
                reason=reason,
                position_base=p[i],
                push_direction=e[i],
                alternatives=tuple((BRANCHES[j], q[i, j].copy()) for j in near),
            )
        )
    logger.info("assessed %d holes: %s", n, {c: sum(v.cls == c for v in verdicts) for c in CLASSES})
    return tuple(verdicts)
