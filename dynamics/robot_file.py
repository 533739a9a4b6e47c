"""The robot file: a robot model, its modal damping and (when it was identified) the band the
identification leaves, as one JSON document with a fingerprint.

    {"format": "rivetplan.robot", "version": 1,
     "robot": RobotModel.to_dict(), "damping_ratio": zeta,
     "tool_mass_kg": m | null        (already folded into link 3 of "robot"; provenance only),
     "identification": null | Calibration.to_dict() plus "records", "software_version", "created",
     "fingerprint": "sha256:<16 hex>"}

The fingerprint is the SHA-256 of the canonical JSON of what a vibration map depends on: the
robot's dynamics (masses, lengths, centroids, inertias, stiffness, gravity) and the damping
ratio. A map records the same quantities (its robot and its gun's damping), so
`map_fingerprint(path)` says which robot a map was built for without reading its arrays. A file
whose stored fingerprint disagrees with its content is refused (edited by hand: delete the
"fingerprint" key and it is recomputed on writing).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from dynamics.errors import InvalidParameterError, MapFileError, RivetplanError
from dynamics.map_file import METADATA_KEY, _metadata, robot_from_dict, software_version
from dynamics.robot import RobotModel, paper_robot

FORMAT = "rivetplan.robot"
FORMAT_VERSION = 1
DEFAULT_DAMPING = 0.02  # MODEL.md
DYNAMICS_KEYS = ("masses", "lengths", "com", "inertia", "stiffness", "gravity")


class RobotFileError(RivetplanError):
    """A robot file is missing, malformed, or its fingerprint disagrees with its content."""

    code = "robot_file_error"


class RobotMapMismatchError(RivetplanError):
    """The vibration map was built for another robot than the one the service runs."""

    code = "robot_map_mismatch"


def fingerprint_of(robot_dict: dict, damping_ratio: float) -> str:
    """'sha256:' and the first 16 hex digits of the canonical JSON of the dynamics and zeta."""
    doc = {k: robot_dict[k] for k in DYNAMICS_KEYS}
    doc["damping_ratio"] = float(damping_ratio)
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class RobotFile:
    """A robot as the service runs it.

    robot : RobotModel; damping_ratio : float -- modal zeta of every mode
    tool_mass_kg : float or None -- identified tool mass (already in robot's link 3)
    identification : dict or None -- the calibration's report (band, intervals, records)
    source : str -- the file it was read from, or "builtin:<name>"
    """

    robot: RobotModel
    damping_ratio: float = DEFAULT_DAMPING
    tool_mass_kg: float | None = None
    identification: dict | None = None
    source: str = "builtin"

    def __post_init__(self):
        z = self.damping_ratio
        if not (isinstance(z, int | float) and 0 <= z < 1):
            raise InvalidParameterError(f"damping_ratio must be in [0, 1), got {z!r}",
                                        [{"field": "damping_ratio", "value": z}])

    @property
    def fingerprint(self) -> str:
        return fingerprint_of(self.robot.to_dict(), self.damping_ratio)

    @property
    def band(self) -> dict | None:
        """The identified band {"stiffness_rel": [3], "stiffness_pct": [3], "damping_ratio":
        [low, high]}, or None for a robot that was not identified."""
        return None if self.identification is None else self.identification.get("band")

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": FORMAT_VERSION, "robot": self.robot.to_dict(),
                "damping_ratio": self.damping_ratio, "tool_mass_kg": self.tool_mass_kg,
                "identification": self.identification, "fingerprint": self.fingerprint}


def builtin_robot() -> RobotFile:
    """The paper's robot with MODEL.md's damping (what runs without RIVETPLAN_ROBOT_FILE)."""
    robot = paper_robot()
    return RobotFile(robot=robot, source=f"builtin:{robot.name}")


def robot_file_from_calibration(cal, records=()) -> RobotFile:
    """The robot file of a `dynamics.identify.Calibration`."""
    ident = cal.to_dict()
    ident["software_version"] = software_version()
    ident["created"] = datetime.now(UTC).isoformat(timespec="seconds")
    ident["record_names"] = [r.name for r in records]
    return RobotFile(robot=cal.robot, damping_ratio=float(cal.damping_ratio),
                     tool_mass_kg=cal.tool_mass_kg, identification=_jsonable(ident),
                     source="identified")


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def robot_file_from_dict(d: dict, source: str = "dict") -> RobotFile:
    """A RobotFile from its JSON document; RobotFileError naming `source` when malformed."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        found = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise RobotFileError(f"robot file {source!r} is not a rivetplan robot file (format "
                             f"{found!r})", [{"file": source, "field": "format"}])
    if not isinstance(d.get("version"), int) or d["version"] > FORMAT_VERSION:
        raise RobotFileError(f"robot file {source!r} has version {d.get('version')!r}; this "
                             f"rivetplan reads up to {FORMAT_VERSION}",
                             [{"file": source, "field": "version"}])
    try:
        robot = robot_from_dict(d["robot"])
        rf = RobotFile(robot=robot, damping_ratio=float(d.get("damping_ratio", DEFAULT_DAMPING)),
                       tool_mass_kg=d.get("tool_mass_kg"),
                       identification=d.get("identification"), source=source)
    except (InvalidParameterError, KeyError, TypeError, ValueError) as exc:
        msg = exc.message if isinstance(exc, InvalidParameterError) else repr(exc)
        raise RobotFileError(f"robot file {source!r} is invalid: {msg}",
                             [{"file": source, "field": "robot"}]) from exc
    stored = d.get("fingerprint")
    if stored is not None and stored != rf.fingerprint:
        raise RobotFileError(
            f"robot file {source!r} says fingerprint {stored} but its content has "
            f"{rf.fingerprint}: it was edited; delete its 'fingerprint' to accept the edit",
            [{"file": source, "field": "fingerprint", "stored": stored,
              "computed": rf.fingerprint}])
    return rf


def read_robot_file(path: str | os.PathLike) -> RobotFile:
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise RobotFileError(f"robot file {str(path)!r} does not exist",
                             [{"file": str(path)}]) from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RobotFileError(f"robot file {str(path)!r} is not readable JSON ({exc})",
                             [{"file": str(path)}]) from exc
    return robot_file_from_dict(d, source=str(path))


def write_robot_file(path: str | os.PathLike, rf: RobotFile) -> None:
    """Write `rf` to `path` as JSON, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(rf.to_dict(), fh, indent=2)
            fh.write("\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def shipped_map_path() -> Path:
    """The path of the vibration map that ships in the package (the builtin robot's)."""
    import importlib.resources

    from dynamics.vibration_map import DEFAULT_MAP

    return Path(str(importlib.resources.files("dynamics").joinpath(DEFAULT_MAP)))


def map_fingerprint(path: str | os.PathLike) -> str:
    """The fingerprint of the robot and damping a map file was built for (metadata only)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            meta = _metadata(path, npz[METADATA_KEY])
    except MapFileError:
        raise
    except Exception as exc:  # unreadable: the map loader reports it in full
        raise MapFileError(f"map file {str(path)!r} cannot be read ({exc})",
                           [{"file": str(path)}]) from exc
    return fingerprint_of(meta["robot"], meta["gun"]["damping_ratio"])


def check_map_matches(rf: RobotFile, map_path: str | os.PathLike) -> None:
    """RobotMapMismatchError, one line naming both fingerprints, unless the map at `map_path`
    was built for `rf`'s robot and damping."""
    theirs = map_fingerprint(map_path)
    if theirs != rf.fingerprint:
        raise RobotMapMismatchError(
            f"robot {rf.source} (fingerprint {rf.fingerprint}) does not match the vibration map "
            f"{map_path} (built for fingerprint {theirs}): rebuild it with "
            f"`rivetplan map build --robot {rf.source} --out MAP`",
            [{"robot_fingerprint": rf.fingerprint, "map_fingerprint": theirs,
              "robot_file": rf.source, "map_file": str(map_path)}])


def renamed(rf: RobotFile, name: str) -> RobotFile:
    return replace(rf, robot=replace(rf.robot, name=name))
