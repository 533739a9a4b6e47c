"""The vibration-map file: one .npz archive of float64 arrays and a JSON metadata string.

The metadata carries a format marker and version, the robot (`RobotModel.to_dict`), the gun
(`Gun.to_dict`), the grid, the software version, the build time (UTC) and the SHA-256 of every
array, so that a truncated or corrupt file, a file that is not a map and a map of other inputs
are all told apart and refused with a `MapFileError` that names the file and the fault. Files
are written to a temporary name and renamed, so an interrupted write never leaves half a map.

This module knows the container only; `dynamics.vibration_map` gives the arrays their meaning.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from dynamics.errors import InvalidParameterError, MapFileError
from dynamics.impact import Gun
from dynamics.robot import Limits, RobotModel

FORMAT = "rivetplan.vibration_map"
FORMAT_VERSION = 1
METADATA_KEY = "metadata"
REQUIRED_KEYS = ("robot", "gun", "grid", "software_version", "built_at", "arrays")
ZIP_MAGIC = b"PK\x03\x04"


def software_version() -> str:
    """The installed rivetplan's version, 'unknown' when it runs from an uninstalled tree."""
    try:
        return importlib.metadata.version("rivetplan")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def array_digest(array: np.ndarray) -> str:
    """SHA-256 of an array's little-endian float64 bytes, hex."""
    return hashlib.sha256(np.ascontiguousarray(array, dtype="<f8").tobytes()).hexdigest()


def write_map_file(path: str | os.PathLike, arrays: dict[str, np.ndarray], metadata: dict) -> None:
    """Write `arrays` (float64) and `metadata` (JSON-ready) to `path`, atomically.

    The format marker, format version and the arrays' shapes and digests are added to the
    metadata here.
    """
    path = Path(path)
    meta = dict(metadata)
    meta["format"] = FORMAT
    meta["format_version"] = FORMAT_VERSION
    meta["arrays"] = {
        name: {"shape": list(a.shape), "dtype": "float64", "sha256": array_digest(a)}
        for name, a in arrays.items()
    }
    payload = {name: np.ascontiguousarray(a, dtype="<f8") for name, a in arrays.items()}
    payload[METADATA_KEY] = np.array(json.dumps(meta, sort_keys=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = path.stat().st_mode & 0o777 if path.exists() else 0o644  # mkstemp makes it 0600
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **payload)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_map_file(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and metadata of a map file, every array checked against its digest.

    Raises MapFileError when the file is missing, is not a map, is truncated or corrupt, or
    was written by a newer format version.
    """
    path = Path(path)
    if not path.is_file():
        raise _error(path, "no such file" if not path.exists() else "not a regular file")
    with path.open("rb") as fh:
        head = fh.read(4)
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise _error(path, "is not a rivetplan vibration map (a single .npy array)")
        with loaded as npz:
            names = set(npz.files)
            if METADATA_KEY not in names:
                raise _error(path, "is not a rivetplan vibration map (no metadata entry)")
            meta = _metadata(path, npz[METADATA_KEY])
            arrays = {name: npz[name] for name in meta["arrays"] if name in names}
    except MapFileError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError) as exc:
        if head != ZIP_MAGIC:
            raise _error(path, "is not a rivetplan vibration map (not an .npz archive)") from exc
        raise _error(path, f"is truncated or corrupt ({type(exc).__name__}: {exc})") from exc
    for name, spec in meta["arrays"].items():
        if name not in arrays:
            raise _error(path, f"is corrupt: array {name!r} is missing")
        a = arrays[name]
        if list(a.shape) != list(spec.get("shape", [])) or a.dtype != np.float64:
            raise _error(
                path,
                f"is corrupt: array {name!r} has shape {list(a.shape)} and dtype {a.dtype}, "
                f"the metadata says {spec.get('shape')} float64",
            )
        if array_digest(a) != spec.get("sha256"):
            raise _error(path, f"is corrupt: array {name!r} does not match its SHA-256")
    return arrays, meta


def _metadata(path: Path, entry: np.ndarray) -> dict[str, Any]:
    if entry.ndim != 0 or entry.dtype.kind != "U":
        raise _error(path, "is not a rivetplan vibration map (metadata is not a JSON string)")
    try:
        meta = json.loads(str(entry[()]))
    except json.JSONDecodeError as exc:
        raise _error(path, f"is corrupt: its metadata is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise _error(path, f"is not a rivetplan vibration map (format marker {found!r})")
    version = meta.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise _error(path, f"is corrupt: format_version {version!r} is not a positive integer")
    if version > FORMAT_VERSION:
        raise _error(
            path,
            f"was written in map format version {version}, this rivetplan "
            f"({software_version()}) reads up to {FORMAT_VERSION}: upgrade or rebuild the map",
        )
    missing = [k for k in REQUIRED_KEYS if k not in meta]
    if missing:
        raise _error(path, f"is corrupt: its metadata lacks {', '.join(missing)}")
    if not isinstance(meta["arrays"], dict):
        raise _error(path, "is corrupt: its metadata's 'arrays' is not a mapping")
    return meta


def robot_from_dict(d: dict) -> RobotModel:
    """The RobotModel of `RobotModel.to_dict()`."""
    return RobotModel(
        name=d["name"],
        masses=d["masses"],
        lengths=d["lengths"],
        com=d["com"],
        inertia=d["inertia"],
        stiffness=d["stiffness"],
        limits=Limits(**d["limits"]),
        joint_min=d["joint_min"],
        joint_max=d["joint_max"],
        home=d["home"],
        gravity=d["gravity"],
    )


def gun_from_dict(d: dict) -> Gun:
    """The Gun of `Gun.to_dict()`."""
    return Gun(**d)


def decode_inputs(path: str | os.PathLike, meta: dict) -> tuple[RobotModel, Gun]:
    """Robot and gun of a map's metadata; MapFileError when they do not describe valid ones."""
    try:
        return robot_from_dict(meta["robot"]), gun_from_dict(meta["gun"])
    except (InvalidParameterError, KeyError, TypeError, ValueError) as exc:
        raise _error(
            Path(path), f"is corrupt: its robot or gun metadata is invalid ({exc})"
        ) from exc


def _error(path: Path, what: str, details: dict | None = None) -> MapFileError:
    entry = {"file": str(path)}
    entry.update(details or {})
    return MapFileError(f"map file {str(path)!r} {what}", [entry])
