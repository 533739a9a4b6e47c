"""One move's inputs: the robot, where it is, where it goes, the limits and the options.

A `MoveRequest` dumps itself as a replayable JSON (`to_json` / `MoveRequest.from_json`), so any
failure logged with it can be reproduced from its log line (ARCHITECTURE.md, principle 3).
Every move is rest to rest: the arm starts and arrives with zero velocity and acceleration.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from dynamics.errors import InvalidParameterError
from dynamics.impact import Gun
from dynamics.robot import N_DOF, Limits, RobotModel
from planner.band import Band

DEFAULT_TOLERANCE_M = 5e-5  # [m] residual tip amplitude below which the gun may fire
DEFAULT_ZETA = Gun().damping_ratio


@dataclass(frozen=True)
class MoveOptions:
    """Options shared by every backend (each reads the ones it needs).

    zeta : float -- modal damping ratio of the flexible joints, in [0, 1)
    settle_tolerance_m : float, [m] -- residual tip amplitude at which the arm counts as settled
    vibration_weight_s : float, [s] -- OCP: weight of the residual modal energy, in seconds per
        E_tol (the energy of a first-mode residual whose tip amplitude is the tolerance)
    residual_fraction : float -- OCP: hard bound on the residual tip amplitude at arrival, as a
        fraction of the tolerance (0 < f <= 1); `math.inf` turns the bound off
    jerk_weight : float -- OCP: weight of the jerk regulariser int (j / j_max)^2 dt against the
        move time (so it changes the objective by at most this fraction)
    """

    zeta: float = DEFAULT_ZETA
    settle_tolerance_m: float = DEFAULT_TOLERANCE_M
    vibration_weight_s: float = 0.005
    residual_fraction: float = 0.9
    jerk_weight: float = 1e-3

    def __post_init__(self):
        def bad(name: str, rule: str):
            value = getattr(self, name)
            raise InvalidParameterError(
                f"options.{name} must be {rule}, got {value!r}",
                [{"field": f"options.{name}", "value": repr(value)}],
            )

        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                bad(f.name, "a number")
            object.__setattr__(self, f.name, float(value))
        if not (0.0 <= self.zeta < 1.0):
            bad("zeta", "in [0, 1)")
        if not (math.isfinite(self.settle_tolerance_m) and self.settle_tolerance_m > 0):
            bad("settle_tolerance_m", "finite and > 0")
        for name in ("vibration_weight_s", "jerk_weight"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                bad(name, "finite and >= 0")
        if not self.residual_fraction > 0 or math.isnan(self.residual_fraction):
            bad("residual_fraction", "> 0 (math.inf for no bound)")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _json_float(getattr(self, f.name)) for f in fields(self)}


def _json_float(value: float) -> float | str:
    return value if math.isfinite(value) else str(value)


def _pose(values, name: str) -> np.ndarray:
    return _vector(values, name, N_DOF)


def _vector(values, name: str, size: int) -> np.ndarray:
    arr = np.array(values, dtype=float)
    if arr.shape != (size,):
        raise InvalidParameterError(
            f"{name} must have shape ({size},), got {arr.shape}", [{"field": name}]
        )
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        j = int(bad[0])
        raise InvalidParameterError(
            f"{name}[{j}] must be finite, got {arr[j]!r}",
            [{"field": name, "index": j, "value": str(arr[j])}],
        )
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class MoveRequest:
    """A rest-to-rest move from `current_q` to `target_q`.

    robot : RobotModel
    current_q, target_q : ndarray, shape (3,), [rad] -- inside the robot's joint range
    limits : Limits -- default `robot.limits`
    options : MoveOptions
    current_state : ndarray, shape (6,), [rad, rad/s] -- the joints' deflection and its rate
        (d, d') at departure: the ringing the arm starts in (default none). The rigid motion
        is rest to rest; the vibration is carried (MODEL.md).
    band : planner.band.Band or None -- robust: the OCP bounds the arrival residual in the
        band's models too (`Band.ocp_models`), and `Move.info["band_wait_s"]` is the wait
        until the worst of them is below the tolerance
    band_states : ndarray, shape (m, 6) -- the departure state in each of those m models
        (the ringing of the blows differs between them; default current_state in each)
    """

    robot: RobotModel
    current_q: np.ndarray
    target_q: np.ndarray
    limits: Limits | None = None
    options: MoveOptions = field(default_factory=MoveOptions)
    current_state: np.ndarray | None = None
    band: Band | None = None
    band_states: np.ndarray | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "current_q", _pose(self.current_q, "current_q"))
        set_(self, "target_q", _pose(self.target_q, "target_q"))
        state = np.zeros(2 * N_DOF) if self.current_state is None else self.current_state
        set_(self, "current_state", _vector(state, "current_state", 2 * N_DOF))
        if isinstance(self.band, dict):
            set_(self, "band", Band(**self.band))
        if self.band is not None and not isinstance(self.band, Band):
            raise InvalidParameterError("band must be a Band or None", [{"field": "band"}])
        if self.band is None:
            set_(self, "band_states", None)
        else:
            m = Band.OCP_MODELS
            states = (np.tile(self.current_state, (m, 1)) if self.band_states is None
                      else np.array(self.band_states, dtype=float))
            if states.shape != (m, 2 * N_DOF) or not np.all(np.isfinite(states)):
                raise InvalidParameterError(
                    f"band_states must be finite with shape ({m}, {2 * N_DOF}), got "
                    f"{states.shape}", [{"field": "band_states"}])
            states.setflags(write=False)
            set_(self, "band_states", states)
        if self.limits is None:
            set_(self, "limits", self.robot.limits)
        if not isinstance(self.limits, Limits):
            raise InvalidParameterError("limits must be a Limits", [{"field": "limits"}])
        if not isinstance(self.options, MoveOptions):
            raise InvalidParameterError("options must be a MoveOptions", [{"field": "options"}])
        lo, hi = self.robot.joint_min, self.robot.joint_max
        for name in ("current_q", "target_q"):
            q = getattr(self, name)
            out = np.flatnonzero((q < lo) | (q > hi))
            if out.size:
                j = int(out[0])
                raise InvalidParameterError(
                    f"{name}[{j}] = {float(q[j])!r} rad is outside the joint range "
                    f"[{float(lo[j])!r}, {float(hi[j])!r}]",
                    [{"field": name, "index": j, "value": float(q[j]),
                      "range": [float(lo[j]), float(hi[j])]}],
                )

    @property
    def distance(self) -> np.ndarray:
        """target_q - current_q, shape (3,), [rad]."""
        return self.target_q - self.current_q

    def to_dict(self) -> dict[str, Any]:
        robot = self.robot.to_dict()
        return {
            "robot": robot,
            "current_q": self.current_q.tolist(),
            "target_q": self.target_q.tolist(),
            "limits": self.limits.to_dict(),
            "options": self.options.to_dict(),
            "current_state": self.current_state.tolist(),
            **({} if self.band is None else {"band": self.band.to_dict(),
                                            "band_states": self.band_states.tolist()}),
        }

    def to_json(self) -> str:
        """A replayable JSON: `MoveRequest.from_json(r.to_json())` is the same move, bit for bit
        (floats are written with Python's shortest round-tripping repr)."""
        return json.dumps(self.to_dict(), separators=(",", ":"))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MoveRequest:
        try:
            robot = dict(data["robot"])
            robot["limits"] = Limits(**robot["limits"])
            options = {k: float(v) for k, v in data.get("options", {}).items()}
            return cls(
                robot=RobotModel(**robot),
                current_q=data["current_q"],
                target_q=data["target_q"],
                limits=Limits(**data["limits"]),
                options=MoveOptions(**options),
                current_state=data.get("current_state"),
                band=data.get("band"),
                band_states=data.get("band_states"),
            )
        except (KeyError, TypeError) as exc:
            raise InvalidParameterError(
                f"not a move request: {exc!r}", [{"field": "request"}]
            ) from exc

    @classmethod
    def from_json(cls, text: str) -> MoveRequest:
        return cls.from_dict(json.loads(text))
