"""The vibration-suitability map: the paper's workspace search (Sect. 4.2, 5.3), built and used.

Every joint turns through [0, 2 pi) on a regular grid; at every grid pose the map holds the
natural frequencies, the peak |delta_j| of each joint and the peak tip deflection of one
rivet's blow train (the exact response, `dynamics.map_build`), together with the robot, gun
and grid it was built for, the software version and the build time. `VibrationMap.lookup`
answers for any pose by periodic interpolation; `statistics` gives the percentiles that set
suitability thresholds.

The default map (paper robot, default gun, 10 deg grid) ships in the package and is read by
`default_map()`. Rebuild it, after any change to the model or the response, with

    rivetplan map build --step-deg 10 --out dynamics/data/default_map.npz
"""

from __future__ import annotations

import importlib.resources
import logging
import math
import os
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import cached_property, lru_cache

import numpy as np
from scipy.ndimage import map_coordinates, spline_filter

from dynamics import map_file
from dynamics.errors import InvalidParameterError, MapFileError
from dynamics.impact import Gun
from dynamics.kinematics import _as_poses
from dynamics.map_build import ProgressCallback, grid_angles, grid_response
from dynamics.response import ImpactResponse
from dynamics.robot import RobotModel, paper_robot

log = logging.getLogger(__name__)

ARRAYS = ("natural_frequencies_hz", "peak_deflection", "peak_tip_deflection")
# scalar fields of the map: name -> (array, component or None, unit, label)
FIELDS: dict[str, tuple[str, int | None, str, str]] = {
    "peak_tip_deflection": ("peak_tip_deflection", None, "m", "peak tip deflection"),
    **{
        f"peak_deflection_j{j + 1}": (
            "peak_deflection",
            j,
            "rad",
            f"peak deflection of joint {j + 1}",
        )
        for j in range(3)
    },
    **{
        f"frequency_{i + 1}": ("natural_frequencies_hz", i, "Hz", f"natural frequency {i + 1}")
        for i in range(3)
    },
}
PERCENTILES = (5.0, 25.0, 50.0, 75.0, 90.0, 95.0, 99.0)
LOOKUP_ORDER = 1  # linear: see bench/map_build.py for its error against cubic splines
DEFAULT_STEP_DEG = 10.0
DEFAULT_MAP = "data/default_map.npz"  # inside the dynamics package
SNAP = 1e-9  # grid coordinates this close to an integer are taken as on the grid


@dataclass(frozen=True)
class MapGrid:
    """A periodic joint grid: counts[j] angles k 2 pi / counts[j], k = 0 .. counts[j] - 1.

    counts : tuple of 3 int -- grid points per joint over [0, 2 pi)
    """

    counts: tuple[int, int, int]

    def __post_init__(self):
        counts = tuple(self.counts)
        ok = len(counts) == 3 and all(
            isinstance(c, int | np.integer) and not isinstance(c, bool) and 1 <= c <= 3600
            for c in counts
        )
        if not ok:
            raise InvalidParameterError(
                f"grid counts must be 3 integers in [1, 3600], got {list(counts)}",
                [{"field": "grid.counts", "value": list(counts)}],
            )
        object.__setattr__(self, "counts", tuple(int(c) for c in counts))

    @classmethod
    def from_step_deg(cls, step_deg: float | tuple[float, float, float]) -> MapGrid:
        """The grid of step `step_deg` [deg] on every joint (or one step per joint).

        Each step must divide 360 deg into a whole number of cells.
        """
        steps = np.broadcast_to(np.asarray(step_deg, dtype=float), (3,))
        counts = []
        for j, step in enumerate(steps):
            n = 360.0 / step if math.isfinite(step) and step > 0 else math.nan
            if not (math.isfinite(n) and abs(n - round(n)) < 1e-9 and 1 <= round(n) <= 3600):
                raise InvalidParameterError(
                    f"grid step of joint {j + 1} must divide 360 deg into 1 to 3600 cells, "
                    f"got {step!r} deg",
                    [{"field": "step_deg", "index": j, "value": float(step)}],
                )
            counts.append(int(round(n)))
        return cls(tuple(counts))

    @property
    def step_rad(self) -> np.ndarray:
        """Grid step per joint, shape (3,), [rad]."""
        return 2.0 * math.pi / np.array(self.counts, dtype=float)

    @property
    def step_deg(self) -> np.ndarray:
        """Grid step per joint, shape (3,), [deg]."""
        return 360.0 / np.array(self.counts, dtype=float)

    @property
    def n_poses(self) -> int:
        return int(np.prod(self.counts))

    def angles(self, joint: int) -> np.ndarray:
        """Grid angles of joint 0, 1 or 2, shape (counts[joint],), [rad]."""
        return grid_angles(self.counts[joint])

    def poses(self) -> np.ndarray:
        """Every grid pose, shape (n1, n2, n3, 3), [rad]."""
        return np.stack(np.meshgrid(*(self.angles(j) for j in range(3)), indexing="ij"), axis=-1)

    def to_dict(self) -> dict:
        return {"counts": list(self.counts), "step_deg": self.step_deg.tolist(), "start_deg": 0.0}

    @classmethod
    def from_dict(cls, d: dict) -> MapGrid:
        return cls(tuple(d["counts"]))


@dataclass(frozen=True, eq=False)
class MapStatistics:
    """Percentiles of every scalar field over the map's grid poses (each pose weighs the same).

    percentiles : tuple of float, [%]
    values : dict, field name (FIELDS) -> ndarray, shape (len(percentiles),), in the field's unit
    """

    percentiles: tuple[float, ...]
    values: dict[str, np.ndarray]

    def value(self, name: str, percentile: float) -> float:
        """The `percentile` [%] of field `name`, one of `percentiles`."""
        _check_field(name)
        if percentile not in self.percentiles:
            raise InvalidParameterError(
                f"percentile {percentile!r} was not computed; have {list(self.percentiles)}",
                [{"field": "percentile", "value": percentile}],
            )
        return float(self.values[name][self.percentiles.index(percentile)])

    def to_dict(self) -> dict:
        return {
            "percentiles": list(self.percentiles),
            "values": {k: v.tolist() for k, v in self.values.items()},
        }


@dataclass(frozen=True, eq=False)
class MapSlice:
    """One field of the map at a fixed theta1, over the theta2-theta3 grid (Figs. 15-19).

    theta1 : float, [rad]; theta2 : ndarray, shape (n2,), [rad]; theta3 : ndarray, shape (n3,),
    [rad]; values : ndarray, shape (n2, n3), in `unit`; name, unit, label : str
    """

    theta1: float
    theta2: np.ndarray
    theta3: np.ndarray
    values: np.ndarray
    name: str
    unit: str
    label: str


@dataclass(frozen=True)
class MapValues(ImpactResponse):
    """The map's quantities at n poses, by attribute or by name: `values["peak_deflection"]`.

    peak_deflection : ndarray, shape (n, 3), [rad]; peak_tip_deflection : ndarray, shape (n,),
    [m]; natural_frequencies_hz : ndarray, shape (n, 3), [Hz]. An ImpactResponse, so a look-up
    stands wherever the exact response does.
    """

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in ARRAYS:
            raise KeyError(f"{name!r}: the map holds {', '.join(ARRAYS)}")
        return getattr(self, name)

    def keys(self) -> tuple[str, ...]:
        return ARRAYS


@dataclass(frozen=True, eq=False)
class VibrationMap:
    """Riveting response on a periodic joint grid, with the inputs it was built from.

    natural_frequencies_hz : ndarray, shape (n1, n2, n3, 3), [Hz], ascending
    peak_deflection : ndarray, shape (n1, n2, n3, 3), [rad] -- max |delta_j| over the window
    peak_tip_deflection : ndarray, shape (n1, n2, n3), [m] -- max |J delta|
    robot, gun, grid : what it was built for (the gun's push direction fixed in the base frame)
    software_version : str; built_at : str, ISO 8601 UTC; build_seconds : float, [s]
    format_version : int -- of the file it was read from (the current one when built)
    """

    robot: RobotModel
    gun: Gun
    grid: MapGrid
    natural_frequencies_hz: np.ndarray
    peak_deflection: np.ndarray
    peak_tip_deflection: np.ndarray
    software_version: str
    built_at: str
    build_seconds: float = math.nan
    format_version: int = map_file.FORMAT_VERSION

    def __post_init__(self):
        shape = self.grid.counts
        for name, tail in zip(ARRAYS, ((3,), (3,), ()), strict=True):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape + tail:
                raise InvalidParameterError(
                    f"{name} must have shape {shape + tail}, got {arr.shape}", [{"field": name}]
                )
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    # -- fields, statistics, slices ---------------------------------------------------------
    def field(self, name: str) -> np.ndarray:
        """Scalar field `name` (one of FIELDS) on the grid, shape (n1, n2, n3), in its unit."""
        array, component, _, _ = FIELDS[_check_field(name)]
        values = getattr(self, array)
        return values if component is None else values[..., component]

    def statistics(self, percentiles=PERCENTILES) -> MapStatistics:
        """Percentiles [%] of every scalar field over the grid poses."""
        pct = tuple(float(p) for p in percentiles)
        return MapStatistics(pct, {n: np.percentile(self.field(n), pct) for n in FIELDS})

    def slice(self, theta1: float, name: str, order: int = LOOKUP_ORDER) -> MapSlice:
        """Field `name` at joint-1 angle theta1 [rad] over the theta2-theta3 grid.

        On a grid theta1 the stored values; between them interpolated along theta1.
        """
        _check_field(name)
        q2, q3 = self.grid.angles(1), self.grid.angles(2)
        poses = np.stack(np.meshgrid([theta1], q2, q3, indexing="ij"), axis=-1).reshape(-1, 3)
        values = self._interpolate(name, self._coordinates(poses), order)
        _, _, unit, label = FIELDS[name]
        return MapSlice(float(theta1), q2, q3, values.reshape(q2.size, q3.size), name, unit, label)

    # -- look-up ----------------------------------------------------------------------------
    def lookup(self, q, order: int = LOOKUP_ORDER) -> MapValues:
        """The stored quantities at poses q by periodic interpolation in every joint angle.

        q : ndarray, shape (n, 3) or (3,), [rad], any real angles
        order : 1 (linear) or 3 (cubic spline); at grid poses both return the stored values
        -> MapValues: peak_deflection (n, 3) [rad], peak_tip_deflection (n,) [m],
           natural_frequencies_hz (n, 3) [Hz], by attribute or by name; peaks never negative
        """
        q = np.atleast_2d(_as_poses(q))
        if q.ndim != 2 or not np.all(np.isfinite(q)):
            raise InvalidParameterError(
                f"q must be finite with shape (n, 3) or (3,), got shape {q.shape}",
                [{"field": "q"}],
            )
        coords = self._coordinates(q)
        values = {name: self._interpolate(name, coords, order) for name in FIELDS}
        return MapValues(
            peak_deflection=np.stack([values[f"peak_deflection_j{j}"] for j in (1, 2, 3)], -1),
            peak_tip_deflection=values["peak_tip_deflection"],
            natural_frequencies_hz=np.stack([values[f"frequency_{i}"] for i in (1, 2, 3)], -1),
        )

    def lookup_field(self, q, name: str, order: int = LOOKUP_ORDER) -> np.ndarray:
        """One field (FIELDS) at poses q, as `lookup` computes it, without the other fields.

        q : ndarray, shape (n, 3), [rad], finite -> ndarray, shape (n,), in the field's unit
        """
        q = np.atleast_2d(_as_poses(q))
        if q.ndim != 2 or not np.all(np.isfinite(q)):
            raise InvalidParameterError(
                f"q must be finite with shape (n, 3) or (3,), got shape {q.shape}",
                [{"field": "q"}],
            )
        return self._interpolate(_check_field(name), self._coordinates(q), order)

    def _coordinates(self, q: np.ndarray) -> np.ndarray:
        """Grid coordinates of poses q (n, 3) [rad]: shape (3, n), in [0, counts)."""
        c = np.mod(q.T / self.grid.step_rad[:, None], np.array(self.grid.counts)[:, None])
        near = np.round(c)
        c = np.where(np.abs(c - near) < SNAP, near, c)
        return np.where(c >= np.array(self.grid.counts)[:, None], 0.0, c)

    def _interpolate(self, name: str, coords: np.ndarray, order: int) -> np.ndarray:
        if order not in (1, 3):
            raise InvalidParameterError(
                f"lookup order must be 1 or 3, got {order!r}", [{"field": "order", "value": order}]
            )
        data = self.field(name) if order == 1 else self._splines[name]
        out = map_coordinates(data, coords, order=order, mode="grid-wrap", prefilter=False)
        return np.maximum(out, 0.0)

    @cached_property
    def _splines(self) -> dict[str, np.ndarray]:
        """Periodic cubic B-spline coefficients of every field (computed on first use)."""
        return {n: spline_filter(self.field(n), order=3, mode="grid-wrap") for n in FIELDS}

    # -- files --------------------------------------------------------------------------------
    @property
    def metadata(self) -> dict:
        """What the file records beside the arrays (JSON-ready)."""
        return {
            "robot": self.robot.to_dict(),
            "gun": self.gun.to_dict(),
            "push_direction": self.gun.push_direction().tolist(),
            "grid": self.grid.to_dict(),
            "software_version": self.software_version,
            "built_at": self.built_at,
            "build_seconds": self.build_seconds,
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the map to `path` (.npz), atomically."""
        map_file.write_map_file(path, {n: getattr(self, n) for n in ARRAYS}, self.metadata)

    @classmethod
    def load(
        cls, path: str | os.PathLike, robot: RobotModel | None = None, gun: Gun | None = None
    ) -> VibrationMap:
        """Read a map; MapFileError if the file is unreadable, not a map, or (when `robot` or
        `gun` is given) built for another robot's dynamics or another gun.

        Limits and joint ranges do not enter the map, so a robot that differs only in them
        matches; a gun matches when its force, pulse, blows, damping and effective push
        direction (`Gun.push_direction()`) are the same.
        """
        arrays, meta = map_file.read_map_file(path)
        stored_robot, stored_gun = map_file.decode_inputs(path, meta)
        if robot is not None and not robot.same_dynamics(stored_robot):
            raise MapFileError(
                f"map file {str(path)!r} was built for robot {stored_robot.name!r} whose "
                f"dynamics differ from those of {robot.name!r} in "
                f"{', '.join(_robot_differences(robot, stored_robot))}: rebuild it for this robot",
                [{"file": str(path), "map_robot": meta["robot"], "robot": robot.to_dict()}],
            )
        if gun is not None and gun_fingerprint(gun) != gun_fingerprint(stored_gun):
            a, b = gun_fingerprint(stored_gun), gun_fingerprint(gun)
            differ = [k for k in a if a[k] != b[k]]
            raise MapFileError(
                f"map file {str(path)!r} was built for another gun (differs in "
                f"{', '.join(differ)}: {', '.join(f'{a[k]} vs {b[k]}' for k in differ)}): "
                "rebuild it for this gun",
                [{"file": str(path), "map_gun": a, "gun": b}],
            )
        try:
            return cls(
                robot=stored_robot,
                gun=stored_gun,
                grid=MapGrid.from_dict(meta["grid"]),
                software_version=str(meta["software_version"]),
                built_at=str(meta["built_at"]),
                build_seconds=float(meta.get("build_seconds", math.nan)),
                format_version=int(meta["format_version"]),
                **{n: arrays[n] for n in ARRAYS},
            )
        except (InvalidParameterError, KeyError, TypeError, ValueError) as exc:
            raise MapFileError(
                f"map file {str(path)!r} is corrupt: its arrays do not fit its grid ({exc})",
                [{"file": str(path)}],
            ) from exc


def gun_fingerprint(gun: Gun) -> dict:
    """What of a gun the map depends on: `Gun.to_dict()` with the effective push direction."""
    d = gun.to_dict()
    d["direction"] = [float(x) for x in gun.push_direction()]
    return d


def _robot_differences(a: RobotModel, b: RobotModel) -> list[str]:
    da, db = a.to_dict(), b.to_dict()
    keys = ("masses", "lengths", "com", "inertia", "stiffness", "gravity")
    return [k for k in keys if not np.allclose(da[k], db[k], rtol=1e-12, atol=0)]


def _check_field(name: str) -> str:
    if name not in FIELDS:
        raise InvalidParameterError(
            f"unknown map field {name!r}; choose one of {', '.join(FIELDS)}",
            [{"field": "quantity", "value": name}],
        )
    return name


def build_map(
    robot: RobotModel | None = None,
    gun: Gun | None = None,
    grid: MapGrid | None = None,
    *,
    workers: int | None = None,
    progress: ProgressCallback | None = None,
) -> VibrationMap:
    """Search the workspace: the exact riveting response at every pose of `grid`.

    robot : default `paper_robot()`; gun : default `Gun()` (push along its push_direction(),
    fixed in the base frame); grid : default 10 deg on every joint
    workers : processes (None: every core for large grids, see `dynamics.map_build`)
    progress : called as progress(poses_done, poses_total)
    """
    robot = robot or paper_robot()
    gun = gun or Gun()
    grid = grid or MapGrid.from_step_deg(DEFAULT_STEP_DEG)
    start = time.perf_counter()
    freqs, peaks = grid_response(robot, gun, grid.counts, workers=workers, progress=progress)
    seconds = time.perf_counter() - start
    log.info("built a %s map of %d poses in %.2f s", grid.counts, grid.n_poses, seconds)
    return VibrationMap(
        robot=robot,
        gun=gun,
        grid=grid,
        natural_frequencies_hz=freqs,
        peak_deflection=peaks[..., :3],
        peak_tip_deflection=peaks[..., 3],
        software_version=map_file.software_version(),
        built_at=datetime.now(UTC).isoformat(timespec="seconds"),
        build_seconds=seconds,
    )


@lru_cache(maxsize=1)
def default_map() -> VibrationMap:
    """The shipped map of `paper_robot()` and `Gun()` on the 10 deg grid (read once, cached)."""
    resource = importlib.resources.files("dynamics").joinpath(DEFAULT_MAP)
    with importlib.resources.as_file(resource) as path:
        if not path.is_file():
            raise MapFileError(
                f"the default map {str(path)!r} is missing from the package; rebuild it with "
                "`rivetplan map build --step-deg 10 --out dynamics/data/default_map.npz`",
                [{"file": str(path)}],
            )
        return VibrationMap.load(path, robot=paper_robot(), gun=Gun())
