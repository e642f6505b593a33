"""Per-unit calibration: the record a board keeps in flash, and how ``calibrate`` finds it.

The record's layout and fields are in ``robotkit/protocol/messages.json``
(``calibration_record``): record version, robot kind, value count, then one float32 per
field in the robot's order, then a CRC-16 of all of it. A host keeps the same record as a
small JSON file (``save``/``load``) with the checksum beside the values, by default in a
per-user data folder (:func:`calibration_dir`), not the working directory.

Records are versioned (``record_version_history``): each field has the version that added
it (``since``), new fields go at the end, and a record of an older version, down to
``min_record_version``, is read with the fields it had, the rest at their defaults. Version
2 gave the quadruped each servo's direction and gain. Records are always written at the
current version.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from robotkit.atomic import atomic_write_text, read_json
from robotkit.protocol.framing import crc16
from robotkit.protocol.messages import ROBOT_KIND_OF, RobotKind, table

RECORD_VERSION: int = table()["calibration_record"]["record_version"]
MIN_RECORD_VERSION: int = table()["calibration_record"]["min_record_version"]
_HEAD = struct.Struct("<BBBB")


class CalibrationError(ValueError):
    """A calibration record that is damaged or belongs to another robot."""


def calibration_dir() -> Path:
    """Where ``robotkit calibrate`` keeps its files unless given a path: the user's data
    folder (platformdirs: ``$XDG_DATA_HOME/robotkit/calibration``, by default
    ``~/.local/share/robotkit/calibration`` on Linux; ``~/Library/Application Support/...``
    on macOS; ``%LOCALAPPDATA%\\robotkit\\...`` on Windows)."""
    import platformdirs

    return Path(platformdirs.user_data_dir("robotkit", appauthor=False)) / "calibration"


def default_calibration_file(robot: str, board: str | None = None) -> Path:
    """The file ``robotkit calibrate ROBOT`` writes and ``--show`` reads by default: one a
    board, ``calibration-BOARD.json`` where the device names its board (an MQTT robot id:
    two pendulums, two files), else ``calibration-ROBOT.json`` (a serial port names none)."""
    return calibration_dir() / f"calibration-{board or robot}.json"


def find_calibration_file(path: str | Path) -> Path:
    """``path`` as given when it exists (or names a folder), else the file of that name in
    :func:`calibration_dir` when there is one there (``--restore calibration-pendulum.json``
    finds what ``calibrate`` saved); else ``path`` as given, so the error names it."""
    given = Path(path)
    if given.exists() or given.parent != Path():
        return given
    kept = calibration_dir() / given
    return kept if kept.exists() else given


def calibration_fields(robot: str, version: int = RECORD_VERSION) -> tuple[tuple[str, float], ...]:
    """(name, default) of each calibration field of ``robot``, in record order, that a
    record of ``version`` holds."""
    fields = table()["calibration_record"]["fields"]
    if robot not in fields:
        raise CalibrationError(f"no calibration fields for robot {robot!r}")
    return tuple(
        (f["name"], float(f["default"])) for f in fields[robot] if f.get("since", 1) <= version
    )


def _wire(robot: str, values: list[float], version: int) -> bytes:
    body = _HEAD.pack(version, ROBOT_KIND_OF[robot], len(values), 0)
    body += np.asarray(values, dtype="<f4").tobytes()
    return body + crc16(body).to_bytes(2, "little")


@dataclass(frozen=True)
class CalibrationRecord:
    """One unit's calibration values, by field name."""

    robot: str
    values: Mapping[str, float] = field(default_factory=dict)
    """Every field of the robot; :meth:`default` fills them from the table."""

    def __post_init__(self) -> None:
        names = [name for name, _ in calibration_fields(self.robot)]
        if list(self.values) != names:
            raise CalibrationError(
                f"{self.robot} calibration needs fields {names}, got {list(self.values)}"
            )
        for name, value in self.values.items():
            if not math.isfinite(value):
                raise CalibrationError(f"calibration field {name} must be finite, got {value}")
        # The record holds float32: keep exactly what the board will store.
        rounded = {name: float(np.float32(value)) for name, value in self.values.items()}
        object.__setattr__(self, "values", rounded)

    @classmethod
    def default(cls, robot: str) -> CalibrationRecord:
        return cls(robot, dict(calibration_fields(robot)))

    def replace(self, **changes: float) -> CalibrationRecord:
        unknown = set(changes) - set(self.values)
        if unknown:
            raise CalibrationError(f"unknown calibration fields: {sorted(unknown)}")
        return CalibrationRecord(self.robot, {**self.values, **changes})

    # -- wire form -------------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        """The record at the current version."""
        return _wire(self.robot, list(self.values.values()), RECORD_VERSION)

    @classmethod
    def _upgraded(cls, robot: str, values: Mapping[str, float]) -> CalibrationRecord:
        """A record from an older version's ``values``: later fields at their defaults."""
        return cls(
            robot, {name: values.get(name, default) for name, default in calibration_fields(robot)}
        )

    @classmethod
    def from_bytes(cls, data: bytes, robot: str) -> CalibrationRecord:
        """Parse and check a record; ``robot`` is the robot it must belong to."""
        if len(data) < _HEAD.size + 2:
            raise CalibrationError(f"calibration record of {len(data)} bytes is too short")
        stored = int.from_bytes(data[-2:], "little")
        if crc16(data[:-2]) != stored:
            raise CalibrationError("calibration record checksum does not match")
        version, kind, count, _ = _HEAD.unpack_from(data)
        if not MIN_RECORD_VERSION <= version <= RECORD_VERSION:
            raise CalibrationError(
                f"calibration record version {version} (this side reads "
                f"{MIN_RECORD_VERSION} to {RECORD_VERSION})"
            )
        expected = ROBOT_KIND_OF.get(robot)
        if kind != expected:
            name = RobotKind(kind).name.lower() if kind in RobotKind._value2member_map_ else kind
            raise CalibrationError(f"calibration record is for robot {name}, not {robot}")
        fields = calibration_fields(robot, version)
        if count != len(fields) or len(data) != _HEAD.size + 4 * count + 2:
            raise CalibrationError(
                f"calibration record holds {count} values, a version {version} {robot} "
                f"record {len(fields)}"
            )
        values = np.frombuffer(data[_HEAD.size : -2], dtype="<f4")
        named = {name: float(v) for (name, _), v in zip(fields, values, strict=True)}
        return cls._upgraded(robot, named)

    # -- file form -------------------------------------------------------------------------
    def save(self, path: str | Path, measured: Mapping[str, object] | None = None) -> None:
        """Write a JSON calibration file (atomic: written beside, then renamed).
        ``measured``: figures that have no record field (end positions, servo gains), kept
        beside the record for the user; :meth:`load` ignores them."""
        path = Path(path)
        document: dict[str, object] = {
            "robot": self.robot,
            "record_version": RECORD_VERSION,
            "values": dict(self.values),
            "crc16": f"0x{int.from_bytes(self.to_bytes()[-2:], 'little'):04X}",
        }
        if measured:
            document["measured"] = dict(measured)
        atomic_write_text(path, json.dumps(document, indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> CalibrationRecord:
        """Read a calibration file; one of an older record version gets the fields added
        since at their defaults (its checksum is of the record it was written as)."""
        try:
            document = read_json(Path(path))
        except ValueError as error:
            raise CalibrationError(f"calibration file {error}") from None
        try:
            robot = str(document["robot"])
            version = int(document.get("record_version", 1))
            values = {k: float(v) for k, v in document["values"].items()}
            checksum = int(str(document["crc16"]), 16)
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise CalibrationError(f"cannot read calibration file {path}: {error}") from None
        if not MIN_RECORD_VERSION <= version <= RECORD_VERSION:
            raise CalibrationError(
                f"calibration file {path}: record version {version} (this side reads "
                f"{MIN_RECORD_VERSION} to {RECORD_VERSION})"
            )
        try:
            names = [name for name, _ in calibration_fields(robot, version)]
            if list(values) != names:
                raise CalibrationError(
                    f"a version {version} {robot} record needs fields {names}, got {list(values)}"
                )
            written = _wire(robot, list(values.values()), version)
            if int.from_bytes(written[-2:], "little") != checksum:
                raise CalibrationError("checksum does not match the values")
            return cls._upgraded(robot, values)
        except CalibrationError as error:
            raise CalibrationError(f"calibration file {path}: {error}") from None


# -- measuring ---------------------------------------------------------------------------
@dataclass(frozen=True)
class EncoderZero:
    """Result of :func:`zero_pendulum_encoder`."""

    old_offset_counts: float
    new_offset_counts: float
    measured_angle_rad: float
    """Where the pendulum read (with the old offset) while it hung."""
    resultant: float
    """Length of the mean (cos, sin) vector: near 1 when it hung still, near 0 spinning."""


def zero_pendulum_encoder(
    record: CalibrationRecord,
    observations: np.ndarray,
    encoder_counts: int = 1024,
    min_resultant: float = 0.3,
) -> EncoderZero:
    """New ``encoder_offset_counts`` from observations taken with the pendulum hanging.

    Hanging must read θ = π (upright 0). The circular mean of the measured angles is used,
    so a pendulum still swinging symmetrically about the bottom measures right too.
    """
    if record.robot != "pendulum":
        raise CalibrationError("the encoder zero is a pendulum calibration")
    cos_sin = np.asarray(observations, dtype=np.float64)[:, :2]
    mean = cos_sin.mean(axis=0)
    resultant = float(np.hypot(*mean))
    if resultant < min_resultant:
        raise CalibrationError(
            f"the pendulum was not hanging still (mean vector length {resultant:.2f}): "
            "let it come to rest and measure again"
        )
    measured = math.atan2(mean[1], mean[0])
    error = math.remainder(measured - math.pi, 2 * math.pi)
    old = record.values["encoder_offset_counts"]
    new = (old + error / (2 * math.pi) * encoder_counts) % encoder_counts
    if np.float32(new) >= encoder_counts:  # a hair below a full turn is stored as 0
        new = 0.0
    return EncoderZero(old, new, measured, resultant)


class CalibratableDevice(Protocol):
    """What calibrating needs from a device (``robotkit.devices.remote.RemoteDevice``)."""

    discrete: bool

    def read_calibration(self) -> bytes: ...

    def write_calibration(self, record: bytes) -> None: ...

    def reset(self, seed: int | None = None) -> Any: ...

    def step(self, action: Any) -> Any: ...


@dataclass(frozen=True)
class CalibrationResult:
    before: CalibrationRecord
    after: CalibrationRecord
    encoder: EncoderZero


def calibrate_pendulum(
    device: CalibratableDevice, samples: int = 100, seed: int | None = None
) -> CalibrationResult:
    """Zero the pendulum encoder: read the record, hold the arm still while the pendulum
    hangs for ``samples`` control periods, write the new offset, read it back to check."""
    before = CalibrationRecord.from_bytes(device.read_calibration(), "pendulum")
    reading = device.reset(seed=seed)
    hold = 2 if device.discrete else np.array([reading.observation[5]], np.float32)
    observations = [device.step(hold).observation for _ in range(samples)]
    encoder = zero_pendulum_encoder(before, np.asarray(observations))
    after = before.replace(encoder_offset_counts=encoder.new_offset_counts)
    device.write_calibration(after.to_bytes())
    stored = CalibrationRecord.from_bytes(device.read_calibration(), "pendulum")
    if stored.to_bytes() != after.to_bytes():
        raise CalibrationError("the device stored a different record than was written")
    return CalibrationResult(before, stored, encoder)
