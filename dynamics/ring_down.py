"""Ring-down records: the arm standing at a pose after an excitation, seen by a tool-tip
accelerometer; their two file formats and their simulation from a robot taken as the truth.

A record holds the pose q, the sensor (axes in the base frame, or a stated sensor frame with
its rotation to the base), the sample rate and the samples, and the excitation: the gun's blow
train (known force, the first blow's time in the record) or a tap (free decay after it).

Formats (README, API.md):
- JSON: one object `{"format": "rivetplan.ring_down", "version": 1, "name", "pose_rad": [3],
  "sample_rate_hz", "sensor": {...}, "excitation": {...}, "samples_m_s2": [[ax, ay, az], ...]}`
  and optionally `"t_s": [n]`, the sample times (checked against the sample rate).
- CSV with a JSON header: the header object (the same keys but the samples) on the first line
  after "# ", then the column row `t_s,ax_m_s2,ay_m_s2,az_m_s2` (`t_s` optional), then one row
  per sample.

Every fault is a `RecordError` whose details name the record and the field.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field

import numpy as np

from dynamics.blow_train import BlowTrain, free_vibration
from dynamics.errors import InvalidParameterError
from dynamics.impact import Gun, unit_vector
from dynamics.kinematics import jacobian
from dynamics.modal import modal_analysis
from dynamics.robot import RobotModel

FORMAT = "rivetplan.ring_down"
FORMAT_VERSION = 1
MIN_DURATION_S = 0.5  # shorter records cannot resolve the slow modes (10 Hz, a few percent)
MIN_SAMPLE_RATE_HZ = 200.0
CLIP_RUN = 3  # this many equal samples at the record's extreme on one axis: a clipped sensor
CSV_COLUMNS = ("ax_m_s2", "ay_m_s2", "az_m_s2")
EXCITATIONS = ("blows", "tap")
SENSOR_FRAMES = ("base", "sensor")


class RecordError(InvalidParameterError):
    """A ring-down record is malformed; details name the record and the field."""

    code = "invalid_request"


def _fail(record: str, fld: str, message: str, **extra) -> RecordError:
    return RecordError(f"record {record!r}: {message}", [{"record": record, "field": fld, **extra}])


@dataclass(frozen=True, eq=False)
class Sensor:
    """The accelerometer.

    frame : "base" (axes of the robot base frame) or "sensor" (axes of a stated frame)
    rotation : ndarray, shape (3, 3) -- a_base = rotation @ a_sensor (identity for "base")
    full_scale_m_s2 : float or None, [m/s^2] -- the range; a sample at it is clipped
    """

    frame: str = "base"
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    full_scale_m_s2: float | None = None

    def to_dict(self) -> dict:
        return {"frame": self.frame, "rotation": np.asarray(self.rotation).tolist(),
                "full_scale_m_s2": self.full_scale_m_s2}


@dataclass(frozen=True, eq=False)
class Excitation:
    """What set the arm ringing.

    kind : "blows" (the gun's train, force known) or "tap" (free decay after time_s)
    time_s : float, [s] -- the first blow (or the tap) after the record's first sample
    gun : Gun -- the blow train (kind "blows"; for a tap only its damping is unused)
    direction : ndarray, shape (3,) -- unit push direction of the gun (or tap), base frame
    """

    kind: str = "blows"
    time_s: float = 0.0
    gun: Gun = field(default_factory=Gun)
    direction: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))

    def to_dict(self) -> dict:
        g = self.gun.to_dict()
        g.pop("damping_ratio")  # the arm's, not the excitation's
        g.pop("direction")
        return {"kind": self.kind, "time_s": self.time_s, "gun": g,
                "direction": np.asarray(self.direction).tolist()}


@dataclass(frozen=True, eq=False)
class RingDownRecord:
    """One ring-down recording.

    name : str -- names the record in every error and report
    q : ndarray, shape (3,), [rad] -- the pose
    sample_rate_hz : float, [Hz]
    samples : ndarray, shape (n, 3), [m/s^2] -- tool-tip acceleration in the sensor's axes
    sensor : Sensor; excitation : Excitation
    """

    name: str
    q: np.ndarray
    sample_rate_hz: float
    samples: np.ndarray
    sensor: Sensor = field(default_factory=Sensor)
    excitation: Excitation = field(default_factory=Excitation)

    def __post_init__(self):
        name = self.name
        if self.q is None:
            raise _fail(name, "pose_rad", "has no pose")
        q = np.asarray(self.q, dtype=float)
        if q.shape != (3,) or not np.all(np.isfinite(q)):
            raise _fail(name, "pose_rad", f"pose must be 3 finite angles [rad], got {q.tolist()}")
        rate = self.sample_rate_hz
        if not (isinstance(rate, int | float) and math.isfinite(rate)
                and rate >= MIN_SAMPLE_RATE_HZ):
            raise _fail(name, "sample_rate_hz",
                        f"sample rate must be >= {MIN_SAMPLE_RATE_HZ:g} Hz, got {rate!r}")
        x = np.asarray(self.samples, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise _fail(name, "samples_m_s2", f"samples must be rows of 3 axes, got {x.shape}")
        bad = np.argwhere(~np.isfinite(x))
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise _fail(name, "samples_m_s2", f"sample {i} axis {j} is not finite ({x[i, j]})",
                        index=i, axis=j)
        if x.shape[0] / rate < MIN_DURATION_S:
            raise _fail(name, "samples_m_s2",
                        f"too short: {x.shape[0]} samples at {rate:g} Hz is "
                        f"{x.shape[0] / rate:.3g} s, at least {MIN_DURATION_S:g} s needed",
                        n_samples=int(x.shape[0]))
        _check_clipping(name, x, self.sensor.full_scale_m_s2)
        if self.excitation.kind not in EXCITATIONS:
            raise _fail(name, "excitation.kind", f"excitation must be one of {EXCITATIONS}")
        if not (math.isfinite(self.excitation.time_s)
                and 0 <= self.excitation.time_s < x.shape[0] / rate - MIN_DURATION_S / 2):
            raise _fail(name, "excitation.time_s",
                        f"excitation time {self.excitation.time_s!r} s must lie in the record "
                        "and leave its ring-down")
        rot = np.asarray(self.sensor.rotation, dtype=float)
        if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise _fail(name, "sensor.rotation", "sensor rotation must be a 3x3 rotation matrix")
        q.setflags(write=False)
        x.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "samples", x)
        object.__setattr__(self, "sample_rate_hz", float(rate))

    @property
    def t(self) -> np.ndarray:
        """Sample times from the first sample, shape (n,), [s]."""
        return np.arange(self.samples.shape[0]) / self.sample_rate_hz

    @property
    def duration_s(self) -> float:
        return self.samples.shape[0] / self.sample_rate_hz

    @property
    def base_samples(self) -> np.ndarray:
        """The samples in base-frame axes, shape (n, 3), [m/s^2]."""
        return self.samples @ np.asarray(self.sensor.rotation).T

    def header(self) -> dict:
        """Everything but the samples (the CSV header)."""
        return {"format": FORMAT, "version": FORMAT_VERSION, "name": self.name,
                "pose_rad": self.q.tolist(), "sample_rate_hz": self.sample_rate_hz,
                "sensor": self.sensor.to_dict(), "excitation": self.excitation.to_dict()}

    def to_dict(self) -> dict:
        return {**self.header(), "samples_m_s2": self.samples.tolist()}

    def to_csv(self) -> str:
        out = io.StringIO()
        out.write("# " + json.dumps(self.header()) + "\n")
        out.write("t_s," + ",".join(CSV_COLUMNS) + "\n")
        for ti, row in zip(self.t, self.samples, strict=True):
            out.write(f"{ti:.9g}," + ",".join(f"{v:.9g}" for v in row) + "\n")
        return out.getvalue()


def _check_clipping(name: str, x: np.ndarray, full_scale: float | None) -> None:
    if full_scale is not None:
        over = np.argwhere(np.abs(x) >= full_scale)
        if over.size:
            i, j = (int(v) for v in over[0])
            raise _fail(name, "samples_m_s2",
                        f"clipped: sample {i} axis {j} reaches the sensor's full scale "
                        f"{full_scale:g} m/s^2", index=i, axis=j)
    for j in range(3):
        col = x[:, j]
        peak = np.max(np.abs(col))
        if peak == 0:
            continue
        at = np.abs(col) == peak
        run = np.convolve(at.astype(int), np.ones(CLIP_RUN, dtype=int), mode="valid")
        hit = np.flatnonzero(run == CLIP_RUN)
        if hit.size:
            raise _fail(name, "samples_m_s2",
                        f"clipped: axis {j} stays at its extreme {peak:g} m/s^2 for "
                        f"{CLIP_RUN} samples from sample {int(hit[0])}",
                        index=int(hit[0]), axis=j)


# -- reading ---------------------------------------------------------------------------------
def _sensor_from(name: str, d) -> Sensor:
    d = d or {}
    if not isinstance(d, dict):
        raise _fail(name, "sensor", "sensor must be an object")
    frame = d.get("frame", "base")
    if frame not in SENSOR_FRAMES:
        raise _fail(name, "sensor.frame", f"sensor frame must be one of {SENSOR_FRAMES}")
    rot = d.get("rotation")
    if frame == "sensor" and rot is None:
        raise _fail(name, "sensor.rotation", "a sensor frame needs its rotation to the base")
    rot = np.eye(3) if rot is None else rot
    try:
        rot = np.asarray(rot, dtype=float)
    except (TypeError, ValueError) as exc:
        raise _fail(name, "sensor.rotation", "sensor rotation must be 3x3 numbers") from exc
    fs = d.get("full_scale_m_s2")
    if fs is not None and not (isinstance(fs, int | float) and fs > 0):
        raise _fail(name, "sensor.full_scale_m_s2", "full scale must be a number > 0")
    return Sensor(frame=frame, rotation=rot, full_scale_m_s2=None if fs is None else float(fs))


def _excitation_from(name: str, d) -> Excitation:
    if not isinstance(d, dict):
        raise _fail(name, "excitation", "the record needs its excitation (blows or tap)")
    kind = d.get("kind")
    if kind not in EXCITATIONS:
        raise _fail(name, "excitation.kind", f"excitation kind must be one of {EXCITATIONS}, "
                                              f"got {kind!r}")
    try:
        direction = unit_vector(d.get("direction", [1.0, 0.0, 0.0]), "direction")
        gun = Gun(**(d.get("gun") or {}))
        time_s = float(d.get("time_s", 0.0))
    except InvalidParameterError as exc:
        raise _fail(name, "excitation", exc.message) from exc
    except (TypeError, ValueError) as exc:
        raise _fail(name, "excitation", f"invalid excitation ({exc})") from exc
    return Excitation(kind=kind, time_s=time_s, gun=gun, direction=direction)


def record_from_dict(d: dict, samples=None, name: str | None = None) -> RingDownRecord:
    """A record from its JSON object (or a CSV header plus `samples`, shape (n, 3))."""
    name = str(d.get("name") or name or "record")
    if d.get("format", FORMAT) != FORMAT:
        raise _fail(name, "format", f"format must be {FORMAT!r}, got {d.get('format')!r}")
    if int(d.get("version", FORMAT_VERSION)) > FORMAT_VERSION:
        raise _fail(name, "version", f"format version {d.get('version')} is newer than "
                                     f"{FORMAT_VERSION}")
    if d.get("pose_rad") is None:
        raise _fail(name, "pose_rad", "has no pose")
    if d.get("sample_rate_hz") is None:
        raise _fail(name, "sample_rate_hz", "has no sample rate")
    raw = d.get("samples_m_s2") if samples is None else samples
    if raw is None:
        raise _fail(name, "samples_m_s2", "has no samples")
    try:
        x = np.asarray(raw, dtype=float)
        q = np.asarray(d["pose_rad"], dtype=float)
    except (TypeError, ValueError) as exc:
        raise _fail(name, "samples_m_s2", f"samples and pose must be numbers ({exc})") from exc
    if d.get("t_s") is not None:
        try:
            t = np.asarray(d["t_s"], dtype=float)
        except (TypeError, ValueError) as exc:
            raise _fail(name, "t_s", f"t_s must be numbers ({exc})") from exc
        if t.shape != (x.shape[0],):
            raise _fail(name, "t_s", f"t_s has {t.size} times for {x.shape[0]} samples")
        _check_times(name, t, d["sample_rate_hz"])
    return RingDownRecord(name=name, q=q, sample_rate_hz=d["sample_rate_hz"], samples=x,
                          sensor=_sensor_from(name, d.get("sensor")),
                          excitation=_excitation_from(name, d.get("excitation")))


def record_from_csv(text: str, name: str = "record") -> RingDownRecord:
    """A record from CSV text: '# {json header}', a column row, then the samples."""
    lines = text.splitlines()
    if not lines or not lines[0].startswith("#"):
        raise _fail(name, "header", "a CSV record starts with '# {json header}'")
    try:
        header = json.loads(lines[0][1:])
    except json.JSONDecodeError as exc:
        raise _fail(name, "header", f"the CSV header is not JSON ({exc})") from exc
    if not isinstance(header, dict):
        raise _fail(name, "header", "the CSV header must be a JSON object")
    name = str(header.get("name") or name)
    rows = list(csv.reader(lines[1:]))
    if not rows:
        raise _fail(name, "samples_m_s2", "has no column row")
    cols = [c.strip() for c in rows[0]]
    missing = [c for c in CSV_COLUMNS if c not in cols]
    if missing:
        raise _fail(name, "columns", f"the CSV lacks the columns {missing}")
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:] if r], dtype=float)
    except ValueError as exc:
        raise _fail(name, "samples_m_s2", f"a CSV value is not a number ({exc})") from exc
    if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] != len(cols):
        raise _fail(name, "samples_m_s2", "every CSV row must have one value per column")
    x = data[:, [cols.index(c) for c in CSV_COLUMNS]]
    if "t_s" in cols and "sample_rate_hz" in header:
        _check_times(name, data[:, cols.index("t_s")], header["sample_rate_hz"])
    return record_from_dict({**header, "name": name}, samples=x)


def _check_times(name: str, t: np.ndarray, rate) -> None:
    if t.size < 2 or not isinstance(rate, int | float) or rate <= 0:
        return
    dt = np.diff(t)
    measured = 1.0 / float(np.median(dt))
    if abs(measured - rate) > 1e-3 * rate or np.ptp(dt) > 0.01 / rate:
        raise _fail(name, "sample_rate_hz",
                    f"sample-rate mismatch: the header says {rate:g} Hz, the time column "
                    f"{measured:.6g} Hz", header_hz=rate, measured_hz=measured)


def read_record(path) -> RingDownRecord:
    """A record file, .json or .csv (by its content: a CSV starts with '#')."""
    from pathlib import Path

    path = Path(path)
    text = path.read_text()
    if text.lstrip().startswith("#"):
        return record_from_csv(text, name=path.stem)
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(path.stem, "file", f"is neither CSV with a JSON header nor JSON ({exc})") \
            from exc
    if not isinstance(d, dict):
        raise _fail(path.stem, "file", "a JSON record must be an object")
    return record_from_dict(d, name=path.stem)


# -- simulation ------------------------------------------------------------------------------
def tip_acceleration(robot: RobotModel, q, zeta: float, excitation: Excitation, t) -> np.ndarray:
    """Exact tool-tip acceleration J delta'' [m/s^2], shape (m, 3), at times t [s] (shape (m,))
    after an excitation at one pose q (3,), with modal damping zeta (MODEL.md: the recoil
    -e F acts on the tool point; a tap is an impulse of gun.force_n * pulse_width_s N s).
    """
    q = np.asarray(q, dtype=float).reshape(1, 3)
    modes = modal_analysis(robot, q)
    jac = jacobian(robot, q)[0]
    phi = modes.shapes[0]
    e = np.asarray(excitation.direction, dtype=float)
    gun = excitation.gun
    b = -(phi.T @ jac.T @ e) * gun.force_n  # modal force of the recoil -e F0
    tau = np.asarray(t, dtype=float) - excitation.time_s
    after = tau >= 0
    tau = np.maximum(tau, 0.0)
    if excitation.kind == "blows":
        train = BlowTrain(modes.omega, zeta, gun)
        _, _, acc = train.state(tau[None, :])
        eta_dd = acc[0] * b  # (m, p)
    else:
        om = modes.omega[0]
        sigma, wd = zeta * om, om * math.sqrt(1 - zeta**2)
        v0 = b * gun.pulse_width_s * 2 / math.pi  # impulse of one half-sine blow
        x, v = free_vibration(0.0, v0, om, sigma, wd, tau[:, None])
        eta_dd = -(om**2) * x - 2 * sigma * v
    eta_dd = np.where(after[:, None], eta_dd, 0.0)
    return eta_dd @ (jac @ phi).T


def simulate_record(robot: RobotModel, q, zeta: float, *, name: str = "sim",
                    excitation: Excitation | None = None, sample_rate_hz: float = 1000.0,
                    duration_s: float = 2.0, snr_db: float | None = 30.0,
                    sensor: Sensor | None = None, rng=None) -> RingDownRecord:
    """A record simulated from a robot taken as the truth: the exact response (modal
    superposition), sampled, in the sensor's axes, plus white Gaussian noise at `snr_db` (the
    ratio of the signal's RMS over all axes to the noise's; None: no noise).

    q : ndarray, shape (3,), [rad]; zeta : modal damping ratio of the truth
    """
    excitation = excitation or Excitation()
    sensor = sensor or Sensor()
    rng = np.random.default_rng(rng)
    n = int(round(duration_s * sample_rate_hz))
    t = np.arange(n) / sample_rate_hz
    acc = tip_acceleration(robot, q, zeta, excitation, t) @ np.asarray(sensor.rotation)
    if snr_db is not None:
        rms = float(np.sqrt(np.mean(acc**2)))
        acc = acc + rng.normal(0.0, rms / 10 ** (snr_db / 20), acc.shape)
    return RingDownRecord(name=name, q=np.asarray(q, dtype=float), sample_rate_hz=sample_rate_hz,
                          samples=acc, sensor=sensor, excitation=excitation)
