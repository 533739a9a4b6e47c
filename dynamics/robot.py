"""The robot model: Table 1 of the paper and the default limits (MODEL.md).

The model is immutable (Pinocchio's Model/Data split): caches and results live elsewhere.
The kinematic structure is the one MODEL.md fixes: joint 1 about base Z, joints 2 and 3 about
the parallel horizontal axis y1, link i along its local x axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from weakref import WeakKeyDictionary

import numpy as np

from dynamics.errors import InvalidParameterError

N_DOF = 3
GRAVITY = 9.81  # [m/s^2], along -Z of the base frame


def _frozen(values, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(values, dtype=float)
    if arr.shape != shape:
        raise InvalidParameterError(
            f"{name} must have shape {shape}, got {arr.shape}", [{"field": name}]
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(
            f"{name} must be finite, got {arr.tolist()}", [{"field": name, "value": arr.tolist()}]
        )
    arr.setflags(write=False)
    return arr


def _positive(arr: np.ndarray, name: str) -> None:
    bad = np.flatnonzero(arr <= 0)
    if bad.size:
        j = int(bad[0])
        raise InvalidParameterError(
            f"{name}[{j}] must be > 0, got {float(arr[j])!r}",
            [{"field": name, "index": j, "value": float(arr[j])}],
        )


@dataclass(frozen=True, eq=False)
class Limits:
    """Per-joint limits, each ndarray shape (3,), all > 0.

    velocity [rad/s], acceleration [rad/s^2], jerk [rad/s^3], torque [N m] (rigid-body torque
    M qdd + H + G; the impact torque is reported beside it, not limited by it).
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    torque: np.ndarray

    def __post_init__(self):
        for name in ("velocity", "acceleration", "jerk", "torque"):
            arr = _frozen(getattr(self, name), (N_DOF,), f"limits.{name}")
            _positive(arr, f"limits.{name}")
            object.__setattr__(self, name, arr)

    def scaled(self, factor: float) -> Limits:
        """The same limits times `factor` (a safety margin below 1)."""
        return Limits(*(factor * getattr(self, n) for n in self.names()))

    @staticmethod
    def names() -> tuple[str, ...]:
        return ("velocity", "acceleration", "jerk", "torque")

    def to_dict(self) -> dict[str, list[float]]:
        return {n: getattr(self, n).tolist() for n in self.names()}


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A three-joint positioning arm with rigid links and flexible joints.

    masses : ndarray, shape (3,), [kg]
    lengths : ndarray, shape (3,), [m] -- a1 (shoulder offset along x1), a2, a3
    com : ndarray, shape (3, 3), [m] -- row i: centroid of link i in its link frame
    inertia : ndarray, shape (3, 3, 3), [kg m^2] -- about each centroid, in the link frame
    stiffness : ndarray, shape (3,), [N m/rad] -- diagonal joint stiffness K
    limits : Limits
    joint_min, joint_max : ndarray, shape (3,), [rad] -- joint position range
    home : ndarray, shape (3,), [rad] -- default start pose
    gravity : float, [m/s^2] -- magnitude, acting along -Z of the base frame
    """

    name: str
    masses: np.ndarray
    lengths: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    stiffness: np.ndarray
    limits: Limits
    joint_min: np.ndarray = field(default_factory=lambda: np.full(N_DOF, -math.pi))
    joint_max: np.ndarray = field(default_factory=lambda: np.full(N_DOF, math.pi))
    home: np.ndarray = field(default_factory=lambda: np.zeros(N_DOF))
    gravity: float = GRAVITY

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "masses", _frozen(self.masses, (N_DOF,), "masses"))
        set_(self, "lengths", _frozen(self.lengths, (N_DOF,), "lengths"))
        set_(self, "com", _frozen(self.com, (N_DOF, 3), "com"))
        set_(self, "inertia", _frozen(self.inertia, (N_DOF, 3, 3), "inertia"))
        set_(self, "stiffness", _frozen(self.stiffness, (N_DOF,), "stiffness"))
        set_(self, "joint_min", _frozen(self.joint_min, (N_DOF,), "joint_min"))
        set_(self, "joint_max", _frozen(self.joint_max, (N_DOF,), "joint_max"))
        set_(self, "home", _frozen(self.home, (N_DOF,), "home"))
        _positive(self.masses, "masses")
        _positive(self.stiffness, "stiffness")
        if np.any(self.lengths < 0) or self.lengths[1] <= 0 or self.lengths[2] <= 0:
            raise InvalidParameterError(
                f"lengths must be a1 >= 0, a2 > 0, a3 > 0, got {self.lengths.tolist()}",
                [{"field": "lengths", "value": self.lengths.tolist()}],
            )
        for i, tensor in enumerate(self.inertia):
            if not np.allclose(tensor, tensor.T, rtol=0, atol=1e-12 * max(1.0, abs(tensor).max())):
                raise InvalidParameterError(
                    f"inertia[{i}] must be symmetric, got {tensor.tolist()}",
                    [{"field": "inertia", "index": i, "value": tensor.tolist()}],
                )
            low = float(np.linalg.eigvalsh(tensor).min())
            if low < -1e-12:
                raise InvalidParameterError(
                    f"inertia[{i}] must be positive semi-definite (smallest eigenvalue {low!r})",
                    [{"field": "inertia", "index": i, "value": tensor.tolist()}],
                )
        if not isinstance(self.limits, Limits):
            raise InvalidParameterError("limits must be a Limits", [{"field": "limits"}])
        if not (math.isfinite(self.gravity) and self.gravity >= 0):
            raise InvalidParameterError(
                f"gravity must be finite and >= 0, got {self.gravity!r}", [{"field": "gravity"}]
            )
        if np.any(self.joint_min >= self.joint_max):
            raise InvalidParameterError(
                f"joint_min must be below joint_max, got {self.joint_min.tolist()} and "
                f"{self.joint_max.tolist()}",
                [{"field": "joint_min"}],
            )

    # -- the kinematic chain, derived from the lengths -------------------------------------
    @property
    def joint_axes(self) -> np.ndarray:
        """Axis of joint i in its own frame, ndarray shape (3, 3), rows (z, y, y)."""
        return np.array([[0.0, 0, 1], [0, 1, 0], [0, 1, 0]])

    @property
    def joint_offsets(self) -> np.ndarray:
        """Origin of joint i in the frame of link i-1 (base for i = 0), shape (3, 3), [m]."""
        a1, a2, _ = self.lengths
        return np.array([[0.0, 0, 0], [a1, 0, 0], [a2, 0, 0]])

    @property
    def tool_offset(self) -> np.ndarray:
        """The tool point in the frame of link 3, shape (3,), [m]."""
        return np.array([self.lengths[2], 0.0, 0.0])

    @property
    def reach(self) -> tuple[float, float]:
        """Inner and outer reach from the joint-2 axis, [m]."""
        _, a2, a3 = self.lengths
        return abs(a2 - a3), a2 + a3

    def with_limits(self, limits: Limits) -> RobotModel:
        """The same robot with other limits."""
        from dataclasses import replace

        return replace(self, limits=limits)

    def to_dict(self) -> dict:
        """A JSON-ready description (the fingerprint stored with a map)."""
        return {
            "name": self.name,
            "masses": self.masses.tolist(),
            "lengths": self.lengths.tolist(),
            "com": self.com.tolist(),
            "inertia": self.inertia.tolist(),
            "stiffness": self.stiffness.tolist(),
            "limits": self.limits.to_dict(),
            "joint_min": self.joint_min.tolist(),
            "joint_max": self.joint_max.tolist(),
            "home": self.home.tolist(),
            "gravity": self.gravity,
        }

    def same_dynamics(self, other: RobotModel) -> bool:
        """True when the physics (not the limits) of both models are equal."""
        keys = ("masses", "lengths", "com", "inertia", "stiffness", "gravity")
        a, b = self.to_dict(), other.to_dict()
        return all(np.allclose(a[k], b[k], rtol=1e-12, atol=0) for k in keys)


_KEYS: WeakKeyDictionary = WeakKeyDictionary()  # RobotModel -> {fields: key}, per instance


def model_key(robot: RobotModel, fields: tuple[str, ...] | None = None) -> str:
    """`repr` of robot.to_dict(), or of its `fields` only: a cache key for what is derived
    from those numbers. Made once per RobotModel instance and field set (a RobotModel is
    hashed by identity and its arrays are read-only, so a key cannot go stale): building it
    at every call was ~1 % of a leg."""
    per = _KEYS.setdefault(robot, {})
    key = per.get(fields)
    if key is None:
        d = robot.to_dict()
        key = per[fields] = repr(d if fields is None else {k: d[k] for k in fields})
    return key


def default_limits() -> Limits:
    """MODEL.md's defaults: velocity from the Fanuc M-20iA data sheet (195, 175, 180 deg/s);
    acceleration 20 rad/s^2 and jerk 400 rad/s^3 (an industrial arm's capability); torque
    150, 300, 90 N m (reached by fast moves of this model, so torque-limited timing matters)."""
    return Limits(
        velocity=np.deg2rad([195.0, 175.0, 180.0]),
        acceleration=np.full(N_DOF, 20.0),
        jerk=np.full(N_DOF, 400.0),
        torque=np.array([150.0, 300.0, 90.0]),
    )


def paper_robot(limits: Limits | None = None) -> RobotModel:
    """Table 1 of Guo et al. (2014): the Fanuc M-20iA's first three joints.

    Masses 10, 20, 20 kg; a1 = 0, a2 = a3 = 0.5 m; inertias diag(0.01, 0.02, 0.02) kg m^2;
    K = diag(78 500) N m/rad; link 1's centroid on the joint-1 axis, links 2, 3 at midpoints.
    Joint range: j1 +-170 deg (data sheet), j2 and j3 a full turn (the paper's search).
    Home: q = (0, -45, 90) deg, the tool 0.707 m in front of the shoulder at its height.
    """
    a = np.array([0.0, 0.5, 0.5])
    return RobotModel(
        name="fanuc_m20ia_paper",
        masses=np.array([10.0, 20.0, 20.0]),
        lengths=a,
        com=np.array([[0.0, 0, 0], [a[1] / 2, 0, 0], [a[2] / 2, 0, 0]]),
        inertia=np.array([np.diag([0.01, 0.02, 0.02])] * 3),
        stiffness=np.full(N_DOF, 78_500.0),
        limits=limits or default_limits(),
        joint_min=np.deg2rad([-170.0, -180.0, -180.0]),
        joint_max=np.deg2rad([170.0, 180.0, 180.0]),
        home=np.deg2rad([0.0, -45.0, 90.0]),
    )
