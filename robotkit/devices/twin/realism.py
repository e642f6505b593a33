"""How far the twin departs from ideal sensing and timing (the sim-to-real knobs)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields, replace
from os import PathLike
from pathlib import Path

import numpy as np

from robotkit.devices.twin.randomize import (
    RANDOMIZE_KEYS,
    RandomRange,
    check_ranges,
    merged,
    randomized_ranges,
    sorted_ranges,
)

HARDWARE_LATENCY_MEDIAN_S = 0.008
"""One-way host-to-board (and board-to-host) median over WiFi: half the 13-16 ms median
round trip of ESP32 pings to a router (thexyzlab.studio, "ESP32 Development Log 01",
2,048 pings)."""
HARDWARE_LATENCY_SIGMA = 0.65
"""Log-normal shape fitted to the same pings: p95/median 2.3-3.4 (30.6/13.3 ms beside the
router, 55.6/16.2 ms through a wall); σ = ln(2.9)/1.645 ≈ 0.65."""
HARDWARE_OBSERVATION_DELAY_MEDIAN_S = 0.008
"""The reading crosses the same link the other way."""
HARDWARE_SERVO_DEADBAND_RAD = 0.0087
"""5 µs deadband (Hitec HS-311 datasheet, the same analog family as the HS-488HB) at
40° per 400 µs of pulse: 0.5°."""
HARDWARE_ARM_BACKLASH_RAD = 0.0175
"""1° of play at the horn and gears: an assumption (no hobby servo sheet states it)."""
HARDWARE_SUPPLY_SAG = 0.15
"""Stall torque rises 17-28% from 4.8 to 6 V (Hitec HS-311: 3.0 → 3.5 kg·cm; Futaba S3003:
3.2 → 4.1 kg·cm): torque ∝ voltage, and a 5 V supply sagging to about 4.3 V under stall
current loses up to 15%."""

CALIBRATION_ERROR_LIMITS = {
    "encoder_offset_counts": 60.0,
    "arm_adc_offset_counts": 80.0,
    "arm_adc_gain": 0.05,
    "servo_offsets_rad": 0.07,
    "imu_pitch_bias_rad": 0.04,
    "imu_roll_bias_rad": 0.04,
}
"""Half-widths of the uniform draws of :meth:`TwinRealism.with_calibration_errors`: an
encoder set screw turned up to 21° (60 of 1024 counts), a feedback potentiometer pressed on
up to 80 ADC counts (3.5°) off with ±5 % gain, a servo horn up to 4° off (a 25-tooth
spline's half tooth is 7.2°), an IMU board mounted up to 2.3° off level. Assumptions sized
to what a hand-assembled kit shows, not measurements."""

PRESETS = ("default", "ideal", "hardware", "randomized")
"""Names after ``twin://`` (``twin`` alone is ``default``); a name ending in ``.toml`` is a
realism file (:func:`load_realism_file`). ``randomized`` is ``default`` with per-episode
draws around it (``robotkit.devices.twin.randomize``), its ranges the robot's."""

REALISM_FILE_SUFFIX = ".toml"


def preset(name: str, robot: str | None = None) -> TwinRealism:
    """The realism of a named preset, or of a realism file (a name ending in ``.toml``);
    ValueError naming the presets for any other name. ``randomized`` needs the ``robot``
    (its ranges are the robot's)."""
    if name.endswith(REALISM_FILE_SUFFIX):
        return load_realism_file(name, robot)
    if name in ("", "default"):
        return TwinRealism()
    if name == "ideal":
        return TwinRealism.ideal()
    if name == "hardware":
        return TwinRealism.hardware()
    if name == "randomized":
        if not robot:
            raise ValueError("twin://randomized's ranges are the robot's: name the robot")
        return TwinRealism.randomized(robot)
    raise ValueError(
        f"unknown twin preset {name!r}: use twin, " + ", ".join(f"twin://{p}" for p in PRESETS[1:])
    )


@dataclass(frozen=True)
class TwinRealism:
    """Sensor and timing imperfections of the twin. Defaults model the paper's hardware."""

    encoder_counts: int = 1024
    """Pendulum encoder resolution in counts per revolution (the board's 10-bit encoder)."""
    arm_counts: int = 4096
    """ADC counts over the servo's full travel (12-bit ADC on the feedback potentiometer)."""
    encoder_noise_counts: float = 0.5
    """Standard deviation of the encoder reading's noise, in counts."""
    arm_noise_counts: float = 2.0
    """Standard deviation of the arm reading's noise, in ADC counts."""
    imu_noise_rad: float = 0.005
    """Quadruped: standard deviation of yaw, pitch and roll noise, in rad."""
    imu_drift_rad_s: float = 0.0005
    """Quadruped: yaw drift rate of the IMU's heading, in rad/s (random sign per episode)."""
    action_latency_s: float = 0.010
    """Time from the host sending an action to the servo receiving it (WiFi + MQTT)."""
    action_jitter_s: float = 0.005
    """Half-width of the uniform jitter added to the action latency."""
    observation_delay_s: float = 0.0
    """How long before the end of a control period the reported sensors were sampled."""
    latency_sigma: float = 0.0
    """> 0: each action's latency is log-normal, ``action_latency_s · exp(σ·N(0, 1))``
    (median ``action_latency_s``, a WiFi link's long right tail) instead of the uniform
    jitter; capped at one control period."""
    observation_delay_sigma: float = 0.0
    """> 0: each reading's delay is log-normal about ``observation_delay_s`` likewise."""
    servo_deadband_rad: float = 0.0
    """The servo ignores a set point that moves less than this from the one it holds."""
    arm_backlash_rad: float = 0.0
    """Play between the servo's potentiometer and the arm: the reported arm angle follows
    the arm only once the arm has moved this far back after a reversal (a play operator)."""
    supply_sag: float = 0.0
    """Per episode, the servos' torque limits are scaled by a factor drawn uniformly from
    ``[1 − supply_sag, 1]``: a battery or USB supply that droops under stall current."""

    # -- calibration errors of one unit (all default to none) -----------------------------
    encoder_offset_counts: float = 0.0
    """Pendulum: the encoder is mounted rotated; it reads this many counts (of the board's
    1024-count encoder) more than the true angle. ``robotkit calibrate`` measures it into
    the record's ``encoder_offset_counts``."""
    arm_adc_offset_counts: float = 0.0
    """Pendulum: the arm's feedback potentiometer reads this many 12-bit ADC counts high."""
    arm_adc_gain: float = 1.0
    """Pendulum: the feedback potentiometer's gain relative to nominal (4095 counts per π)."""
    servo_offsets_rad: tuple[float, ...] = ()
    """Per servo (the pendulum has one, the quadruped 8, in servo order): the joint sits
    this far from its set point (a horn mounted a spline tooth off). Empty: none."""
    reversed_servos: tuple[int, ...] = ()
    """Servos mounted the other way round: a positive command turns them the wrong way."""
    servo_strength: tuple[float, ...] = ()
    """Per servo: its stiffness, damping and torque limit as a fraction of nominal (a worn
    or under-powered servo, for ``robotkit check``). Empty: all 1."""
    imu_pitch_bias_rad: float = 0.0
    """Quadruped: the IMU reads this much pitch with the robot standing level."""
    imu_roll_bias_rad: float = 0.0
    """Quadruped: the IMU reads this much roll with the robot standing level."""

    # -- one unit's servos and pendulum as ``robotkit identify`` fits them (default: the model's)
    servo_stiffness: tuple[float, ...] = ()
    """Per servo: its stiffness (the position servo's gain kp) as a factor of the model's
    (pendulum 2.0 N·m/rad, quadruped 10 N·m/rad). Empty: all 1."""
    servo_damping: tuple[float, ...] = ()
    """Per servo: its viscous damping (the servo's kv and its joint's damping) as a factor
    of the model's (pendulum 0.21, quadruped 0.15 N·m·s/rad). Empty: all 1."""
    servo_torque: tuple[float, ...] = ()
    """Per servo: its torque limit (stall torque) as a factor of the model's (pendulum 0.32,
    quadruped 0.92 N·m); over the damping it sets the servo's top speed. Empty: all 1."""
    pendulum_damping: float = 1.0
    """Pendulum: the pendulum joint's viscous damping as a factor of the model's
    (0.0015 N·m·s/rad)."""

    # -- domain randomisation (default: none, the twin is the same every episode) ---------
    randomize: tuple[RandomRange, ...] = ()
    """Ranges the twin draws from at every reset, around the figures above
    (``robotkit.devices.twin.randomize``; a realism file's ``[randomize]`` table)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.supply_sag < 1.0:
            raise ValueError(f"supply_sag must lie in [0, 1), got {self.supply_sag}")
        if self.encoder_counts < 16 or self.arm_counts < 16:
            raise ValueError("encoder and arm resolution must be at least 16 counts")
        for name in (
            "encoder_noise_counts",
            "arm_noise_counts",
            "imu_noise_rad",
            "imu_drift_rad_s",
            "action_latency_s",
            "action_jitter_s",
            "observation_delay_s",
            "latency_sigma",
            "observation_delay_sigma",
            "servo_deadband_rad",
            "arm_backlash_rad",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)}")
        for name in ("servo_stiffness", "servo_damping", "servo_torque"):
            if any(not (math.isfinite(v) and v > 0.0) for v in getattr(self, name)):
                raise ValueError(f"{name} values must be positive, got {getattr(self, name)}")
        if not (math.isfinite(self.pendulum_damping) and self.pendulum_damping > 0.0):
            raise ValueError(f"pendulum_damping must be positive, got {self.pendulum_damping}")
        if not self.arm_adc_gain > 0.0:
            raise ValueError(f"arm_adc_gain must be positive, got {self.arm_adc_gain}")
        if any(not 0.0 < s <= 1.0 for s in self.servo_strength):
            raise ValueError(f"servo_strength values must lie in (0, 1], got {self.servo_strength}")
        if any(index < 0 for index in self.reversed_servos):
            raise ValueError(f"reversed_servos are servo indices, got {self.reversed_servos}")
        for name in ("servo_offsets_rad", "servo_strength", "reversed_servos"):
            value = getattr(self, name)
            if not all(math.isfinite(v) for v in value):
                raise ValueError(f"{name} must be finite, got {value}")
        if not all(isinstance(r, RandomRange) for r in self.randomize):
            raise ValueError(
                "randomize takes RandomRange values (a realism file's [randomize] table; a "
                f"twin URL's query cannot set them), got {self.randomize}"
            )

    @classmethod
    def ideal(cls) -> TwinRealism:
        """Exact sensing, no latency: the twin as a textbook simulator."""
        return cls(
            encoder_counts=1 << 24,
            arm_counts=1 << 24,
            encoder_noise_counts=0.0,
            arm_noise_counts=0.0,
            imu_noise_rad=0.0,
            imu_drift_rad_s=0.0,
            action_latency_s=0.0,
            action_jitter_s=0.0,
            observation_delay_s=0.0,
        )

    @classmethod
    def hardware(cls) -> TwinRealism:
        """What the paper blames, at published magnitudes (``sim_models/pendulum/README.md``
        names each figure's source): WiFi/MQTT latency with a long tail in both directions,
        a hobby servo's deadband, gear play and a sagging supply."""
        return cls(
            action_latency_s=HARDWARE_LATENCY_MEDIAN_S,
            latency_sigma=HARDWARE_LATENCY_SIGMA,
            observation_delay_s=HARDWARE_OBSERVATION_DELAY_MEDIAN_S,
            observation_delay_sigma=HARDWARE_LATENCY_SIGMA,
            encoder_noise_counts=1.0,
            arm_noise_counts=4.0,
            servo_deadband_rad=HARDWARE_SERVO_DEADBAND_RAD,
            arm_backlash_rad=HARDWARE_ARM_BACKLASH_RAD,
            supply_sag=HARDWARE_SUPPLY_SAG,
        )

    @classmethod
    def randomized(cls, robot: str) -> TwinRealism:
        """The default twin with ``robot``'s ranges of ``twin://randomized``
        (``randomize.RANDOMIZED_RANGES``) drawn around it every episode."""
        return cls(randomize=randomized_ranges(robot))

    def with_changes(self, **changes: object) -> TwinRealism:
        return replace(self, **changes)  # type: ignore[arg-type]

    def check_randomize(self, robot: str) -> None:
        """ValueError for a ``randomize`` range ``robot``'s twin cannot apply (a key of the
        other robot, or a factor of a figure this realism leaves at 0)."""
        figures = {key: getattr(self, key) for key, spec in RANDOMIZE_KEYS.items() if spec.realism}
        check_ranges(self.randomize, robot, figures)

    def with_calibration_errors(self, robot: str, seed: int, servos: int) -> TwinRealism:
        """A copy with one unit's calibration errors drawn from ``seed``: uniform within
        :data:`CALIBRATION_ERROR_LIMITS`; ``servos`` offsets (1 for the pendulum, 8 for the
        quadruped). The same seed always gives the same unit."""
        rng = np.random.default_rng(seed)
        limits = CALIBRATION_ERROR_LIMITS
        offsets = tuple(float(v) for v in rng.uniform(-1, 1, servos) * limits["servo_offsets_rad"])
        if robot == "pendulum":
            draw = rng.uniform(-1, 1, 3)
            return self.with_changes(
                encoder_offset_counts=float(draw[0] * limits["encoder_offset_counts"]),
                arm_adc_offset_counts=float(draw[1] * limits["arm_adc_offset_counts"]),
                arm_adc_gain=float(1.0 + draw[2] * limits["arm_adc_gain"]),
                servo_offsets_rad=offsets,
            )
        draw = rng.uniform(-1, 1, 2)
        return self.with_changes(
            servo_offsets_rad=offsets,
            imu_pitch_bias_rad=float(draw[0] * limits["imu_pitch_bias_rad"]),
            imu_roll_bias_rad=float(draw[1] * limits["imu_roll_bias_rad"]),
        )

    def calibration_errors(self) -> dict[str, object]:
        """The calibration-error fields that differ from none (for reports and tests)."""
        none = TwinRealism()
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name in _ERROR_FIELDS and getattr(self, f.name) != getattr(none, f.name)
        }


_ERROR_FIELDS = (
    "encoder_offset_counts",
    "arm_adc_offset_counts",
    "arm_adc_gain",
    "servo_offsets_rad",
    "reversed_servos",
    "servo_strength",
    "imu_pitch_bias_rad",
    "imu_roll_bias_rad",
)
"""The fields that describe one unit's calibration errors, not the twin's sensing."""


def realism_for(robot: str, name: str) -> TwinRealism:
    """The preset ``name`` as the twin of ``robot`` takes it: the quadruped's ``hardware``
    leaves out the deadband and gear play that only the pendulum's one servo models. A
    realism file must be ``robot``'s."""
    if name.endswith(REALISM_FILE_SUFFIX):
        return load_realism_file(name, robot)
    realism = preset(name, robot)
    if robot == "quadruped" and name == "hardware":
        realism = realism.with_changes(servo_deadband_rad=0.0, arm_backlash_rad=0.0)
    return realism


# -- realism files (``robotkit identify`` writes them; ``twin://my-robot.toml`` loads one) ---
FILE_KEYS = ("robot", "base", "realism", "randomize", "fit", "measured")
"""Top-level keys of a realism file: ``robot`` (whose twin it describes), ``base`` (the
preset its ``[realism]`` table changes, default ``default``), ``[realism]`` (TwinRealism
fields by name), ``[randomize]`` (``key = [low, high]`` ranges drawn every episode around
that realism, on top of the base's own if it is ``randomized``:
``robotkit.devices.twin.randomize.RANDOMIZE_KEYS``), and ``[fit]`` and ``[measured]``
(what identify found; not loaded)."""


def load_realism_file(path: str | PathLike[str], robot: str | None = None) -> TwinRealism:
    """The realism a TOML file describes (see :data:`FILE_KEYS`). ValueError, naming the
    file, for a missing or unreadable file, an empty one or one that sets nothing (no base,
    no ``[realism]`` field, no ``[randomize]`` range), unknown keys or fields, a value of the
    wrong type or out of range, or a file of another robot than ``robot``."""
    file = Path(path)
    data = _read_toml(file)
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        raise ValueError(f"{file}: unknown keys {', '.join(unknown)}; a realism file has "
                         f"{', '.join(FILE_KEYS)}")  # fmt: skip
    owner = data.get("robot", robot)
    if robot is not None and owner != robot:
        raise ValueError(f"{file} describes the {owner}'s twin, not the {robot}'s")
    base = data.get("base", "default")
    if not isinstance(base, str) or base.endswith(REALISM_FILE_SUFFIX) or base not in PRESETS:
        raise ValueError(f"{file}: base must be one of {', '.join(PRESETS)}, got {base!r}")
    table = data.get("realism", {})
    if not isinstance(table, dict):
        raise ValueError(f"{file}: realism must be a table ([realism])")
    if not data or ("base" not in data and not table and not data.get("randomize")):
        # a file that loads as the default twin is a mistake (an empty save, the wrong file)
        what = "is empty" if not data else "sets nothing for the twin"
        raise ValueError(
            f"{file} {what}: a realism file names a base preset, [realism] fields or "
            "[randomize] ranges (robotkit identify writes one; sim_models/*/README.md lists "
            "the fields)"
        )
    changes = _file_fields(file, table)
    try:
        realism = realism_for(str(owner or ""), base).with_changes(**changes)
        ranges = _file_ranges(data.get("randomize", {}))
        realism = realism.with_changes(randomize=merged(realism.randomize, ranges))
        if owner:
            realism.check_randomize(str(owner))
    except ValueError as error:
        raise ValueError(f"{file}: {error}") from None
    return realism


def _file_ranges(table: object) -> tuple[RandomRange, ...]:
    """``[randomize]``'s ranges: each key a list ``[low, high]`` of two numbers."""
    if not isinstance(table, dict):
        raise ValueError("randomize must be a table ([randomize])")
    ranges = []
    for key, value in table.items():
        if key not in RANDOMIZE_KEYS:
            raise ValueError(f"unknown randomize key {key!r}: use {', '.join(RANDOMIZE_KEYS)}")
        pair = _typed("tuple[float, ...]", value)
        if not isinstance(pair, tuple) or len(pair) != 2:
            raise ValueError(f"randomize.{key} must be a range [low, high], got {value!r}")
        ranges.append(RandomRange(key, float(pair[0]), float(pair[1])))
    return sorted_ranges(ranges)


def _read_toml(file: Path) -> dict[str, object]:
    try:
        import tomllib
    except ImportError:  # Python 3.10
        raise ValueError("a realism file needs Python 3.11 or later") from None
    if not file.is_file():
        raise ValueError(f"no realism file {file} (write one with robotkit identify)")
    try:
        return tomllib.loads(file.read_text("utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise ValueError(f"{file}: cannot read it as TOML: {error}") from None


def _file_fields(file: Path, table: dict[str, object]) -> dict[str, object]:
    """``[realism]``'s values, each checked against its TwinRealism field's type."""
    known = {f.name: str(f.type) for f in fields(TwinRealism) if f.name != "randomize"}
    changes: dict[str, object] = {}
    for key, value in table.items():
        if key == "randomize":
            raise ValueError(f"{file}: ranges go in their own table, [randomize]")
        if key not in known:
            raise ValueError(f"{file}: unknown realism field {key!r}")
        converted = _typed(known[key], value)
        if converted is None:
            raise ValueError(f"{file}: realism.{key} must be {_kind(known[key])}, got {value!r}")
        changes[key] = converted
    return changes


def _typed(annotation: str, value: object) -> object | None:
    """``value`` as a field of ``annotation`` wants it; None when it does not fit."""
    if annotation.startswith("tuple"):
        if not isinstance(value, list):
            return None
        items = [_typed(annotation.removeprefix("tuple[").split(",")[0], v) for v in value]
        return None if any(item is None for item in items) else tuple(items)
    if isinstance(value, bool):
        return None
    if annotation == "int":
        return value if isinstance(value, int) else None
    return float(value) if isinstance(value, int | float) else None


def _kind(annotation: str) -> str:
    if annotation.startswith("tuple"):
        return "a list of " + ("integers" if "int" in annotation else "numbers")
    return "an integer" if annotation == "int" else "a number"


def realism_file_text(
    robot: str,
    realism: TwinRealism,
    names: tuple[str, ...],
    tables: dict[str, dict[str, object]],
    header: tuple[str, ...] = (),
) -> str:
    """A realism file for ``robot``: the fields ``names`` of ``realism`` in ``[realism]``
    (on top of the ``default`` preset) and ``tables`` (``fit``, ``measured``) after it;
    ``header`` lines become comments at the top."""
    lines = [f"# {line}" for line in header]
    lines += [f"robot = {json.dumps(robot)}", 'base = "default"', "", "[realism]"]
    lines += [f"{name} = {_toml_value(getattr(realism, name))}" for name in names]
    for title, table in tables.items():
        lines += ["", f"[{title}]"]
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
    return "\n".join(lines) + "\n"


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _toml_float(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(str(value))


def _toml_float(value: float) -> str:
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    text = f"{value:.6g}"
    return text if any(c in text for c in ".en") else text + ".0"
