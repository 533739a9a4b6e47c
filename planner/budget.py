"""The work a request may ask for, estimated before the work starts.

Every parameter that scales a plan's time or memory is bounded here by an estimate made before
anything of its size is allocated; a request over a limit gets `TooLargeError` (413
`too_large`) whose details name the estimate, its value and the limit:

- `blow_samples`: the blow trains' coarse grid, holes x IK branches x blows x samples per blow
  (planner.suitability confirms every branch with the exact response, dynamics.peaks);
- `samples_per_rivet`: the same grid for one pose (its memory, one pose at a time);
- `plan_duration_s`: the plan's clock, a lower bound of every move's time (its distance under
  the velocity, acceleration and jerk limits) plus every dwell; the validator and every
  download sample this clock;
- `move_samples`: one move's validation grid (its lower-bound time over the validator's step);
- `download_samples`: a download's rows, the plan's duration times the rate asked for.

The limits are a `Budget` value (the service fills it from RIVETPLAN_* settings); its
defaults serve a real cell: a 5000-hole plan at the default gun and limits is far inside
every one of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dynamics.blow_train import samples_per_blow
from dynamics.errors import TooLargeError
from dynamics.impact import Gun
from dynamics.modal import modal_analysis
from dynamics.robot import Limits, RobotModel

BRANCHES_PER_HOLE = 4  # IK branches assessed per hole (front/back x up/down)
VALIDATION_STEP_S = 1e-3  # planner.validate.MAX_STEP_S: a move's validation grid step
MAX_GRID_SAMPLES = 3_000_000  # any one time grid, whatever the budget (a last guard)
TOP_FREQUENCY_MARGIN = 1.1  # on the sampled workspace's highest natural frequency
_TOP_HZ: dict[int, tuple[RobotModel, float]] = {}


@dataclass(frozen=True)
class Budget:
    """Limits on the estimated work of one request (see the module docstring).

    max_blow_samples : int -- holes x branches x blows x samples per blow
    max_samples_per_rivet : int -- blows x samples per blow, one pose
    max_plan_duration_s : float, [s] -- the plan's estimated duration
    max_move_samples : int -- one move's validation samples
    max_download_samples : int -- rows of one download (duration x rate)
    """

    max_blow_samples: int = 200_000_000
    max_samples_per_rivet: int = 1_000_000
    max_plan_duration_s: float = 14_400.0
    max_move_samples: int = 60_000
    max_download_samples: int = 10_000_000


def _too_large(estimate: str, value: float, limit: float, setting: str, what: str,
               **extra) -> TooLargeError:
    return TooLargeError(
        f"{what}: the estimated {estimate} is {value:.6g}, above the limit {limit:.6g} "
        f"({setting})",
        [{"estimate": estimate, "value": float(value), "limit": float(limit),
          "setting": setting, **extra}],
    )


def top_frequency_hz(robot: RobotModel) -> float:
    """An estimate of the highest natural frequency over the workspace, [Hz]: the highest of
    4096 seeded random poses, times TOP_FREQUENCY_MARGIN (cached per robot)."""
    hit = _TOP_HZ.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1]
    q = np.random.default_rng(0).uniform(robot.joint_min, robot.joint_max, (4096, 3))
    top = float(np.max(modal_analysis(robot, q).frequencies_hz)) * TOP_FREQUENCY_MARGIN
    _TOP_HZ[id(robot)] = (robot, top)
    return top


def rivet_samples(gun: Gun, top_hz: float) -> int:
    """The blow train's coarse grid for one pose: blows x samples per blow."""
    return gun.blows * samples_per_blow(gun, 2 * math.pi * top_hz)


def check_pattern(n_holes: int, gun: Gun, robot: RobotModel, budget: Budget) -> None:
    """Before any hole is assessed: the blow trains' grid and the dwells' total time."""
    per_rivet = rivet_samples(gun, top_frequency_hz(robot))
    if per_rivet > budget.max_samples_per_rivet:
        raise _too_large("samples_per_rivet", per_rivet, budget.max_samples_per_rivet,
                         "RIVETPLAN_MAX_SAMPLES_PER_RIVET",
                         "the gun's blow train is too finely sampled (blows x samples per blow;"
                         " fewer blows or a higher frequency_hz)",
                         blows=gun.blows, frequency_hz=gun.frequency_hz)
    total = n_holes * BRANCHES_PER_HOLE * per_rivet
    if total > budget.max_blow_samples:
        raise _too_large("blow_samples", total, budget.max_blow_samples,
                         "RIVETPLAN_MAX_BLOW_SAMPLES",
                         "the pattern's blow trains are too much work (holes x branches x blows"
                         " x samples per blow)", holes=n_holes, blows=gun.blows)
    dwell = n_holes * gun.duration_s
    if dwell > budget.max_plan_duration_s:
        raise _too_large("plan_duration_s", dwell, budget.max_plan_duration_s,
                         "RIVETPLAN_MAX_PLAN_DURATION_S",
                         "the riveting alone lasts too long (holes x blows / frequency_hz)",
                         holes=n_holes, dwell_s=gun.duration_s)


def min_move_time(distance, limits: Limits) -> np.ndarray:
    """A lower bound on the time of rest-to-rest moves, shape (m,), [s].

    distance : ndarray, shape (m, 3), [rad]. Per joint the move takes at least d / v (the
    velocity limit), 2 sqrt(d / a) (accelerate, then brake) and (32 d / j)^(1/3) (jerk
    alone); a move takes at least its slowest joint's largest bound.
    """
    d = np.abs(np.atleast_2d(np.asarray(distance, dtype=float)))
    with np.errstate(over="ignore"):
        t = np.maximum.reduce([d / limits.velocity, 2 * np.sqrt(d / limits.acceleration),
                               np.cbrt(32 * d / limits.jerk)])
    return t.max(axis=1)


def check_moves(distances: Sequence, limits: Limits, dwell_s: float, budget: Budget) -> None:
    """After ordering, before any move is timed: each move's validation grid and the plan's
    duration (the moves' lower bounds plus `dwell_s`, every dwell's blows)."""
    if len(distances) == 0:
        return
    t = min_move_time(np.asarray(distances, dtype=float).reshape(-1, 3), limits)
    k = int(np.argmax(t))
    samples = t[k] / VALIDATION_STEP_S
    if samples > budget.max_move_samples:
        raise _too_large("move_samples", samples, budget.max_move_samples,
                         "RIVETPLAN_MAX_MOVE_SAMPLES",
                         f"move {k} lasts at least {t[k]:.6g} s under these limits",
                         move=k, min_move_time_s=float(t[k]), limits=limits.to_dict())
    total = float(t.sum()) + dwell_s
    if total > budget.max_plan_duration_s:
        raise _too_large("plan_duration_s", total, budget.max_plan_duration_s,
                         "RIVETPLAN_MAX_PLAN_DURATION_S",
                         "the plan lasts too long under these limits (moves at least "
                         f"{float(t.sum()):.6g} s, riveting {dwell_s:.6g} s)",
                         limits=limits.to_dict())


def check_duration(duration_s: float, budget: Budget, stage: str) -> None:
    """A plan's actual duration (firing waits included) before it is validated or sampled."""
    if not math.isfinite(duration_s) or duration_s > budget.max_plan_duration_s:
        raise _too_large("plan_duration_s", duration_s, budget.max_plan_duration_s,
                         "RIVETPLAN_MAX_PLAN_DURATION_S",
                         f"the plan lasts too long ({stage})", stage=stage)


def check_download(duration_s: float, rate_hz: float, budget: Budget) -> None:
    """A download's rows (duration x rate) before it starts."""
    rows = duration_s * rate_hz
    if rows > budget.max_download_samples:
        raise _too_large("download_samples", rows, budget.max_download_samples,
                         "RIVETPLAN_MAX_DOWNLOAD_SAMPLES",
                         f"a {duration_s:.6g} s plan at {rate_hz:g} Hz is too many rows; ask "
                         "for a lower rate_hz", duration_s=duration_s, rate_hz=rate_hz)


def check_grid(what: str, samples: int) -> None:
    """The last guard of any time grid (validation, sampling): MAX_GRID_SAMPLES, whatever the
    budget, raised before the grid is allocated (a request the estimates let through)."""
    if samples > MAX_GRID_SAMPLES:
        raise _too_large(f"{what}_samples", samples, MAX_GRID_SAMPLES,
                         "planner.budget.MAX_GRID_SAMPLES", f"the {what} grid is too large")
