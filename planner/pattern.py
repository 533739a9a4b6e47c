"""The rivet-hole pattern: holes in the panel frame, the panel's pose, the gun.

Conventions
-----------
- Positions are in metres in the panel frame; `PanelFrame` places that frame in the robot base
  frame (roll-pitch-yaw as ROS/URDF: R = Rz(yaw) Ry(pitch) Rx(roll), fixed axes).
- A hole's normal is the direction the gun pushes along at that hole, into the panel (MODEL.md
  and API.md: the push direction e defaults to the panel normal). A CAD export with outward
  normals negates them (or sets gun.direction). The sign of e does not change any |delta|; it
  flips the sign of the impact torque J^T e F.
- Normals within `dynamics.impact.UNIT_TOLERANCE` of unit length are normalised, others refused
  (`dynamics.impact.unit_vector`); one already unit to rounding (4 ulp) is kept as given, so
  `pattern_to_dict` / `pattern_from_dict` round-trips bit for bit.

Every refusal is a `PatternError` (or `TooLargeError`) whose message names the hole (id and
index) and the field: "hole 'r12' (index 11): position[2] is nan", with details
[{"index": 11, "id": "r12", "field": "holes[11].position", "value": [...]}].
"""

from __future__ import annotations

import csv
import json
import logging
import math
import numbers
from collections.abc import Callable
from dataclasses import InitVar, dataclass, field, fields
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from scipy.spatial.transform import Rotation

from dynamics.errors import InvalidParameterError
from dynamics.impact import Gun, unit_vector
from planner.errors import PatternError, TooLargeError

logger = logging.getLogger(__name__)

MAX_HOLES = 5000
UNITS = {"m": 1.0, "mm": 1e-3}
CSV_HEADER = ("id", "x", "y", "z", "nx", "ny", "nz")
_UNIT_ROUNDING = 4 * np.finfo(float).eps  # |norm - 1| below this: already unit, not rescaled
_GUN_FIELDS = tuple(f.name for f in fields(Gun))

Fail = Callable[[str, str, Any], NoReturn]  # (message, field, value) -> raises


def _jsonable(value: Any) -> Any:
    """`value` with arrays as lists and non-finite floats as strings (safe for JSON details)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value if value is None or isinstance(value, str | int | float) else repr(value)


def _is_number(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool | np.bool_)


def _vec3(value: Any, name: str, fail: Fail) -> np.ndarray:
    """Three finite numbers as a read-only float array, shape (3,); else `fail(...)`."""
    if isinstance(value, np.ndarray):
        if value.shape != (3,):
            fail(f"{name} must be 3 numbers, got an array of shape {value.shape}", name, value)
        items = value.tolist()
    elif isinstance(value, list | tuple):
        items = list(value)
    else:
        fail(f"{name} must be a list of 3 numbers, got {type(value).__name__}", name, value)
    if len(items) != 3:
        fail(f"{name} must be 3 numbers, got {len(items)}", name, value)
    out = np.empty(3)
    for k, x in enumerate(items):
        if not _is_number(x):
            fail(f"{name}[{k}] must be a number, got {x!r}", name, value)
        try:
            out[k] = float(x)
        except OverflowError:
            fail(f"{name}[{k}] is out of range", name, value)
        if not math.isfinite(out[k]):
            fail(f"{name}[{k}] is {out[k]}", name, value)
    out.setflags(write=False)
    return out


def _fail_field(message: str, name: str, value: Any) -> NoReturn:
    raise PatternError(message, [{"field": name, "value": _jsonable(value)}])


def _check_size(n: int, max_holes: Any, more: bool = False) -> None:
    """Refuse a bad `max_holes` (PatternError) or `n` holes above it (TooLargeError)."""
    if isinstance(max_holes, bool) or not isinstance(max_holes, int) or max_holes < 1:
        _fail_field(f"max_holes must be an integer >= 1, got {max_holes!r}", "max_holes",
                    max_holes)
    if n > max_holes:
        count = f"more than {max_holes}" if more else f"{n}"
        raise TooLargeError(f"the pattern has {count} holes; max_holes is {max_holes}",
                            [{"field": "holes", "n_holes": n, "max_holes": max_holes}])


@dataclass(frozen=True, eq=False)
class Hole:
    """One rivet hole, in the panel frame (validated by the `HolePattern` that holds it).

    id : str -- non-empty, unique within its pattern
    position : ndarray, shape (3,), [m] -- panel frame
    normal : ndarray, shape (3,), or None -- unit normal (the push direction), panel frame
    """

    id: str
    position: np.ndarray
    normal: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class PanelFrame:
    """The pose of the panel frame in the robot base frame.

    translation : ndarray, shape (3,), [m] -- origin of the panel frame in the base frame
    rpy : ndarray, shape (3,), [rad] -- roll, pitch, yaw; R = Rz(yaw) Ry(pitch) Rx(roll)
    """

    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rpy: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        object.__setattr__(self, "translation",
                           _vec3(self.translation, "frame.translation", _fail_field))
        object.__setattr__(self, "rpy", _vec3(self.rpy, "frame.rpy", _fail_field))

    @property
    def rotation(self) -> np.ndarray:
        """R, shape (3, 3): panel-frame components -> base-frame components."""
        return Rotation.from_euler("xyz", self.rpy).as_matrix()  # extrinsic x, y, z

    def points_to_base(self, p) -> np.ndarray:
        """Points, shape (3,) or (n, 3), [m], panel frame -> base frame: R p + t, same shape."""
        return np.asarray(p, dtype=float) @ self.rotation.T + self.translation

    def directions_to_base(self, d) -> np.ndarray:
        """Directions, shape (3,) or (n, 3), panel frame -> base frame: R d, same shape."""
        return np.asarray(d, dtype=float) @ self.rotation.T

    def to_dict(self) -> dict:
        return {"translation": self.translation.tolist(), "rpy": self.rpy.tolist()}


def _check_hole(hole: Any, index: int, seen: dict[str, int]) -> Hole:
    """`hole` checked and normalised (float read-only arrays, unit normal); else PatternError."""
    hid = getattr(hole, "id", None)
    named = isinstance(hid, str) and hid.strip() != ""
    where = f"hole {hid!r} (index {index})" if named else f"hole at index {index}"

    def fail(message: str, name: str, value: Any) -> NoReturn:
        raise PatternError(f"{where}: {message}", [{
            "index": index, "id": hid if named else None,
            "field": f"holes[{index}].{name}" if name else f"holes[{index}]",
            "value": _jsonable(value)}])

    if not isinstance(hole, Hole):
        fail(f"must be a Hole, got {type(hole).__name__}", "", hole)
    if not named:
        fail(f"id must be a non-empty string, got {hid!r}", "id", hid)
    if hid in seen:
        fail(f"id duplicates the hole at index {seen[hid]}", "id", hid)
    seen[hid] = index
    position = _vec3(hole.position, "position", fail)
    normal = None
    if hole.normal is not None:
        given = _vec3(hole.normal, "normal", fail)
        try:
            normal = unit_vector(given, "normal")
        except InvalidParameterError as exc:
            fail(exc.message, "normal", given)
        if abs(float(np.linalg.norm(given)) - 1.0) <= _UNIT_ROUNDING:
            normal = given  # unit to rounding: kept bit for bit, so a written pattern reads back
        normal.setflags(write=False)
    return Hole(hid, position, normal)


@dataclass(frozen=True, eq=False)
class HolePattern:
    """A panel's holes, the panel's pose and the gun: everything a plan needs about the work.

    holes : tuple of Hole -- 1 to `max_holes`, ids unique, panel frame
    frame : PanelFrame -- pose of the panel frame in the base frame
    gun : Gun -- the rivet gun; its `direction`, when set, is in the base frame
    max_holes : int, init only -- more holes are refused with TooLargeError (default 5000)
    """

    holes: tuple[Hole, ...]
    frame: PanelFrame = field(default_factory=PanelFrame)
    gun: Gun = field(default_factory=Gun)
    max_holes: InitVar[int] = MAX_HOLES

    def __post_init__(self, max_holes: int):
        if not isinstance(self.holes, list | tuple):
            _fail_field(f"holes must be a list of Hole, got {type(self.holes).__name__}",
                        "holes", self.holes)
        _check_size(len(self.holes), max_holes)
        if not self.holes:
            _fail_field("holes must hold at least one hole, got none", "holes", [])
        if not isinstance(self.frame, PanelFrame):
            _fail_field(f"frame must be a PanelFrame, got {type(self.frame).__name__}",
                        "frame", self.frame)
        if not isinstance(self.gun, Gun):
            _fail_field(f"gun must be a Gun, got {type(self.gun).__name__}", "gun", self.gun)
        seen: dict[str, int] = {}
        holes = tuple(_check_hole(h, i, seen) for i, h in enumerate(self.holes))
        object.__setattr__(self, "holes", holes)
        has = np.array([h.normal is not None for h in holes])
        normals = np.array([np.full(3, np.nan) if h.normal is None else h.normal for h in holes])
        for name, arr in (("_positions", np.array([h.position for h in holes])),
                          ("_normals", normals), ("_has_normal", has)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.holes)

    @property
    def ids(self) -> tuple[str, ...]:
        """Hole ids, in pattern order, length n."""
        return tuple(h.id for h in self.holes)

    @property
    def positions(self) -> np.ndarray:
        """Hole positions, shape (n, 3), [m], panel frame (read-only)."""
        return self._positions

    @property
    def normals(self) -> np.ndarray:
        """Unit normals, shape (n, 3), panel frame; NaN rows where a hole has none."""
        return self._normals

    @property
    def has_normal(self) -> np.ndarray:
        """Whether each hole has a normal, shape (n,), bool."""
        return self._has_normal

    def positions_base(self) -> np.ndarray:
        """Hole positions, shape (n, 3), [m], base frame."""
        return self.frame.points_to_base(self._positions)

    def normals_base(self) -> np.ndarray:
        """Unit normals, shape (n, 3), base frame; NaN rows where a hole has none."""
        return self.frame.directions_to_base(self._normals)

    def push_directions(self) -> np.ndarray:
        """The gun's unit push direction e at each hole, shape (n, 3), base frame.

        `gun.direction` when set; else the hole's normal where it has one (API.md: a normal is
        the direction the gun pushes along, into the panel); else (1, 0, 0).
        """
        n = len(self.holes)
        if self.gun.direction is not None:
            return np.tile(self.gun.direction, (n, 1))
        e = np.tile([1.0, 0.0, 0.0], (n, 1))
        e[self._has_normal] = self.normals_base()[self._has_normal]
        return e

    def same_as(self, other: HolePattern) -> bool:
        return pattern_to_dict(self) == pattern_to_dict(other)


def _object(obj: Any, name: str, allowed: tuple[str, ...]) -> dict:
    """`obj` checked to be a dict with only `allowed` keys; else PatternError naming `name`."""
    if not isinstance(obj, dict):
        _fail_field(f"{name} must be an object, got {type(obj).__name__}", name, obj)
    unknown = sorted(set(obj) - set(allowed), key=str)
    if unknown:
        _fail_field(f"{name} has unknown field(s) {unknown}; allowed: {list(allowed)}",
                    name, unknown)
    return obj


def _gun_from_dict(obj: Any) -> Gun:
    obj = _object(obj, "gun", _GUN_FIELDS)
    kwargs = dict(obj)
    for key, value in obj.items():
        name = f"gun.{key}"
        if key == "direction":
            if value is not None:
                kwargs[key] = _vec3(value, name, _fail_field)
        elif not _is_number(value):
            _fail_field(f"{name} must be a number, got {value!r}", name, value)
        elif key == "blows":
            if not float(value).is_integer():
                _fail_field(f"{name} must be an integer, got {value!r}", name, value)
            kwargs[key] = int(value)
    try:
        return Gun(**kwargs)
    except InvalidParameterError as exc:
        raise PatternError(exc.message, exc.details) from None


def pattern_from_dict(obj: Any, max_holes: int = MAX_HOLES) -> HolePattern:
    """A `HolePattern` from the JSON object of API.md (SI units), defaults filled in.

    Wrong types, unknown fields and invalid values give PatternError; more than `max_holes`
    holes gives TooLargeError (checked before any hole is read).
    """
    obj = _object(obj, "pattern", ("holes", "frame", "gun"))
    if "holes" not in obj:
        _fail_field("holes is required", "holes", None)
    raw = obj["holes"]
    if not isinstance(raw, list):
        _fail_field(f"holes must be a list, got {type(raw).__name__}", "holes", raw)
    _check_size(len(raw), max_holes)
    holes = []
    for i, h in enumerate(raw):
        h = _object(h, f"holes[{i}]", ("id", "position", "normal"))
        for key in ("id", "position"):
            if key not in h:
                where = f"hole {h['id']!r} (index {i})" if "id" in h else f"hole at index {i}"
                raise PatternError(f"{where}: {key} is required", [{
                    "index": i, "id": h.get("id"), "field": f"holes[{i}].{key}"}])
        holes.append(Hole(h["id"], h["position"], h.get("normal")))
    frame = _object(obj.get("frame", {}), "frame", ("translation", "rpy"))
    gun = _gun_from_dict(obj.get("gun", {}))
    return HolePattern(tuple(holes), PanelFrame(**frame), gun, max_holes=max_holes)


def pattern_to_dict(p: HolePattern) -> dict:
    """The JSON object of API.md for `p`; `pattern_from_dict` reads it back to the same pattern."""
    return {
        "holes": [{"id": h.id, "position": h.position.tolist(),
                   "normal": None if h.normal is None else h.normal.tolist()} for h in p.holes],
        "frame": p.frame.to_dict(),
        "gun": p.gun.to_dict(),
    }


def _scale(unit: Any) -> float:
    if unit not in UNITS:
        raise PatternError(f"unit must be one of {sorted(UNITS)}, got {unit!r}",
                           [{"field": "unit", "value": _jsonable(unit)}])
    return UNITS[unit]


def _csv_cells(line: str) -> list[str]:
    """The cells of one CSV line, double-quoted cells unquoted, surrounding blanks stripped."""
    return [c.strip() for c in next(csv.reader([line], skipinitialspace=True))]


def pattern_from_csv(text: str, unit: str = "m", frame: PanelFrame | None = None,
                     gun: Gun | None = None, max_holes: int = MAX_HOLES) -> HolePattern:
    """A `HolePattern` from CSV rows `id,x,y,z[,nx,ny,nz]`.

    The first row is a header when none of its x, y, z cells is a number; it must then read
    `id,x,y,z[,nx,ny,nz]` (any case). Blank lines and lines starting with `#` are skipped. The
    first row fixes the column count (4, or 7 with normals); in a 7-column file a row may leave
    all three normal cells empty (no normal). `unit` ("m" or "mm") scales positions, not normals.
    Every refusal names the line number (1-based) as well as the hole.
    """
    scale = _scale(unit)
    _check_size(0, max_holes)
    holes: list[Hole] = []
    lines: list[int] = []
    width = None
    for ln, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            cells = _csv_cells(line)
        except csv.Error as exc:
            raise PatternError(f"line {ln}: not a CSV row ({exc})",
                               [{"line": ln, "field": "csv", "value": line}]) from None

        def fail(message: str, cells=cells, ln=ln) -> NoReturn:
            raise PatternError(f"line {ln}: {message}",
                               [{"line": ln, "field": "csv", "value": cells}])

        if width is None:
            width = len(cells)
            if width not in (4, 7):
                fail(f"expected 4 columns (id,x,y,z) or 7 (id,x,y,z,nx,ny,nz), got {width}")
            if not any(_parses(c) for c in cells[1:4]):
                if [c.lower() for c in cells] != list(CSV_HEADER[:width]):
                    fail(f"header must read {','.join(CSV_HEADER[:width])}, got {','.join(cells)}")
                continue
        if len(cells) != width:
            fail(f"expected {width} columns like the first row, got {len(cells)}")
        _check_size(len(holes) + 1, max_holes, more=True)
        nums = []
        for name, c in zip(CSV_HEADER[1:width], cells[1:], strict=True):
            if not _parses(c) and not (name.startswith("n") and c == ""):
                fail(f"{name} must be a number, got {c!r}")
            nums.append(float(c) if c else None)
        normal = None
        if width == 7 and nums[3:] != [None] * 3:
            if None in nums[3:]:
                fail("nx, ny, nz must all be numbers or all be empty")
            normal = nums[3:]
        holes.append(Hole(cells[0], [scale * x for x in nums[:3]], normal))
        lines.append(ln)
    if width is None:
        _fail_field("the CSV holds no holes", "holes", [])
    try:
        return HolePattern(tuple(holes), frame or PanelFrame(), gun or Gun(), max_holes=max_holes)
    except PatternError as exc:
        index = exc.details[0].get("index") if exc.details else None
        if index is None:
            raise
        ln = lines[index]
        raise PatternError(f"line {ln}: {exc.message}", [{**exc.details[0], "line": ln}]) from None


def _parses(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def pattern_to_csv(p: HolePattern, unit: str = "m") -> str:
    """`p`'s holes as CSV with a header (the frame and gun are not carried); ids are quoted.

    Written with `repr` of every float, so `pattern_from_csv` reads the same holes back
    (exactly in metres). Ids holding a line break are refused: a CSV row is one line.
    """
    scale = _scale(unit)
    cols = 7 if p.has_normal.any() else 4
    rows = [",".join(CSV_HEADER[:cols])]
    for i, h in enumerate(p.holes):
        if "\n" in h.id or "\r" in h.id:
            raise PatternError(f"hole {h.id!r} (index {i}): id holds a line break; CSV cannot",
                               [{"index": i, "id": h.id, "field": f"holes[{i}].id"}])
        cells = ['"' + h.id.replace('"', '""') + '"']
        cells += [repr(x / scale) for x in h.position.tolist()]
        if cols == 7:
            cells += ["", "", ""] if h.normal is None else [repr(x) for x in h.normal.tolist()]
        rows.append(",".join(cells))
    return "\n".join(rows) + "\n"


def read_pattern(path: str | Path, unit: str = "m", max_holes: int = MAX_HOLES, *,
                 frame: PanelFrame | None = None, gun: Gun | None = None) -> HolePattern:
    """A `HolePattern` from a `.json` (API.md, SI; it carries its own frame and gun, so `unit`
    must be "m" and `frame`, `gun` None) or a `.csv` file (see `pattern_from_csv`).

    OSError (a missing file) propagates; everything about the content is a PatternError.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise PatternError(f"{path}: suffix must be .json or .csv, got {path.suffix!r}",
                           [{"field": "path", "value": str(path)}])
    _scale(unit)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PatternError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})",
                           [{"field": "path", "value": str(path)}]) from None
    if suffix == ".csv":
        p = pattern_from_csv(text, unit, frame, gun, max_holes)
    else:
        if unit != "m" or frame is not None or gun is not None:
            raise PatternError(f"{path}: a JSON pattern is in SI units and carries its own "
                               "frame and gun; unit, frame, gun apply to CSV only",
                               [{"field": "unit", "value": unit}])
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise PatternError(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: "
                               f"{exc.msg}", [{"field": "path", "line": exc.lineno}]) from None
        p = pattern_from_dict(obj, max_holes)
    logger.info("read %d holes from %s", len(p), path)
    return p
