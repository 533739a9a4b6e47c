"""The paper's "suitable regions for riveting": where in the front workspace every pose rivets
with little vibration.

A regular grid of tool points in the base frame covers the front workspace (x from 0 to the
reach, y and z across it); at each point every IK branch is judged as a hole would be
(planner.suitability.assess_holes: usable branches, the map's screening, the exact response,
the least-vibration branch) for the default gun pushing along base +x (normals along x). A
point is suitable when its best branch is; the region is the set of suitable points. Its
extent is reported as the bounding box, the volume (points x cell volume) and its share of the
reachable front workspace; `section` cuts it at a fixed y or z for a picture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynamics.impact import Gun
from dynamics.robot import RobotModel
from planner.errors import InvalidParameterError
from planner.pattern import Hole, HolePattern, PanelFrame
from planner.suitability import CLASSES, Thresholds, assess_holes

DEFAULT_STEP_M = 0.05
MAX_POINTS = 200_000


@dataclass(frozen=True, eq=False)
class SuitableRegion:
    """Classes of a grid of tool points (base frame).

    x, y, z : ndarray, shapes (nx,), (ny,), (nz,), [m] -- grid axes
    cls : ndarray, shape (nx, ny, nz), int -- index into CLASSES (0 suitable .. 3 unreachable)
    peak_tip_m : ndarray, shape (nx, ny, nz), [m] -- best branch's peak (nan: unreachable)
    step_m : float, [m]; gun : Gun -- pushing along +x
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    cls: np.ndarray
    peak_tip_m: np.ndarray
    step_m: float
    gun: Gun

    @property
    def suitable(self) -> np.ndarray:
        return self.cls == 0

    def extent(self) -> dict:
        """Bounding box [m], volume [m^3], counts and share of the reachable points."""
        s = self.suitable
        reach = self.cls != 3
        idx = np.nonzero(s)
        box = None
        if idx[0].size:
            box = {a: [float(v[i].min()), float(v[i].max())]
                   for a, v, i in zip("xyz", (self.x, self.y, self.z), idx, strict=True)}
        return {"n_points": int(self.cls.size), "n_reachable": int(reach.sum()),
                "n_suitable": int(s.sum()), "share_of_reachable":
                float(s.sum() / reach.sum()) if reach.any() else 0.0,
                "volume_m3": float(s.sum() * self.step_m**3), "bounding_box_m": box,
                "counts": {c: int((self.cls == k).sum()) for k, c in enumerate(CLASSES)}}

    def section(self, axis: str, value: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                        float]:
        """The classes on the grid plane nearest `axis` = value ("y": an x-z plane, "z": x-y).

        -> (horizontal axis values (nx,), vertical axis values, cls (nx, n_other), the plane's
        actual coordinate [m])
        """
        if axis == "y":
            k = int(np.argmin(np.abs(self.y - value)))
            return self.x, self.z, self.cls[:, k, :], float(self.y[k])
        if axis == "z":
            k = int(np.argmin(np.abs(self.z - value)))
            return self.x, self.y, self.cls[:, :, k], float(self.z[k])
        raise InvalidParameterError(f"section axis must be 'y' or 'z', got {axis!r}",
                                    [{"field": "axis", "value": axis}])


def suitable_region(robot: RobotModel, vmap=None, step_m: float = DEFAULT_STEP_M,
                    thresholds: Thresholds | None = None) -> SuitableRegion:
    """Judge every grid point of the front workspace (module docstring).

    step_m : grid step [m], the grid spans x in [0, R], y and z in [-R, R], R the outer reach
    """
    reach = robot.reach[1]
    n_axis = int(np.floor(reach / step_m + 1e-9))
    if not (np.isfinite(step_m) and step_m > 0) or (n_axis + 1) * (2 * n_axis + 1) ** 2 \
            > MAX_POINTS:
        raise InvalidParameterError(
            f"step_m must be > 0 and leave at most {MAX_POINTS} grid points, got {step_m!r}",
            [{"field": "step_m", "value": step_m}])
    x = np.arange(0, n_axis + 1) * step_m
    yz = np.arange(-n_axis, n_axis + 1) * step_m
    pts = np.stack(np.meshgrid(x, yz, yz, indexing="ij"), -1).reshape(-1, 3)
    normal = np.array([1.0, 0.0, 0.0])
    holes = tuple(Hole(f"p{i}", p, normal) for i, p in enumerate(pts))
    gun = Gun()
    pattern = HolePattern(holes, PanelFrame(), gun, max_holes=len(holes))
    verdicts = assess_holes(robot, pattern, thresholds, vmap)
    cls = np.array([CLASSES.index(v.cls) for v in verdicts]).reshape(x.size, yz.size, yz.size)
    peak = np.array([np.nan if v.peak_tip_deflection_m is None else v.peak_tip_deflection_m
                     for v in verdicts]).reshape(cls.shape)
    return SuitableRegion(x, yz.copy(), yz.copy(), cls, peak, float(step_m), gun)
