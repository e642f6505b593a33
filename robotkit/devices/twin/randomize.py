"""Domain randomisation: per-episode draws of a twin's plant and link around its realism.

A realism carries ``randomize``, a tuple of :class:`RandomRange`: each names a key of
:data:`RANDOMIZE_KEYS` and a ``[low, high]`` range. At every reset the twin draws each key
uniformly from its range (from a generator seeded by the reset's seed, so a seeded episode
and the unseeded ones after it are reproducible) and applies it on top of its realism:

- a **factor** key multiplies the twin's own figure, the one its realism gives (the model's,
  or what ``robotkit identify`` fitted), so a range is a range *around* that twin;
- an **offset** key (the IMU biases) is added to the realism's figure, in its unit (rad).

Per-servo keys draw each servo's factor on its own; ``link_mass`` draws each body's.

``twin://randomized`` is the default twin with :data:`RANDOMIZED_RANGES` of its robot; a
realism file's ``[randomize]`` table sets ranges by key (``servo_torque = [0.8, 1.1]``).
Each default range's constant below says where its figures come from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

# -- the ranges of ``twin://randomized``, each with its source -----------------------------
SERVO_TORQUE_RANGE = (0.75, 1.10)
"""Servo stall torque (the torque limit), a factor of the model's: pendulum 0.32 N·m (the
HS-488HB sheet at 4.8 V), quadruped 0.92 N·m (the MG996R sheet at 4.8 V). Low end: the
supply sag of ``twin://hardware`` (down to 0.85: stall torque ∝ supply voltage, a 5 V
supply sagging to 4.3 V, ``realism.HARDWARE_SUPPLY_SAG``) on a unit 10 % below its sheet
(an assumption: hobby servo sheets state no tolerance), 0.85 · 0.9 ≈ 0.77. High end: a
supply that holds 5.3 V rather than the sheets' 4.8 V: the sheets' 17-28 % from 4.8 to 6 V
(HS-311 3.0 → 3.5, Futaba S3003 3.2 → 4.1 kg·cm), pro rata about +10 %."""
SERVO_STIFFNESS_RANGE = (0.8, 1.25)
"""The position loop's gain kp, a factor of the model's (pendulum 2.0, quadruped
10 N·m/rad). No sheet gives it: the model's is chosen (``sim_models/*/README.md``), so a
factor 1.25 either way is an assumption, wider than the 10 % within which ``robotkit
identify`` recovers a unit's (``docs/bring-up.md``): a fitted twin's error lies inside it."""
SERVO_DAMPING_RANGE = (0.8, 1.25)
"""The servo's viscous damping (kv and its joint's damping, so torque / damping is its top
speed), a factor of the model's. The MG996R sheet's speed changes 18 % from 4.8 to 6 V
(0.17 → 0.14 s/60°); a factor 1.25 either way covers that and a unit's spread (an
assumption; identify recovers it to 10-15 %)."""
PENDULUM_DAMPING_RANGE = (0.5, 2.0)
"""The pendulum joint's damping, a factor of the authors' twin's 0.0015 N·m·s/rad. That is
one unit's bearing; a bearing's viscous loss varies with its grease, seals and preload: a
factor 2 either way is an assumption (identify measures a unit's to 10 %)."""
PENDULUM_LENGTH_RANGE = (0.9, 1.1)
"""The dowel's length, a factor of the model's 0.30 m, which is itself an assumption
(``sim_models/pendulum/README.md``: a typical 12 in. dowel cut): ±3 cm of where it is cut
and where the tip weight sits. The dowel's mass (11 g) scales with it; the tip moves with
its end."""
TIP_MASS_RANGE = (2.0 / 3.0, 4.0 / 3.0)
"""The tip weight, a factor of the design facts' 9 g: 6-12 g, a nut or washer one size
either way (an assumption)."""
LATENCY_RANGE = (0.5, 2.0)
"""The action latency's median, a factor of the realism's (default 10 ms): 5-20 ms covers
``twin://hardware``'s one-way 8 ms (half the 13.3-16.2 ms median round trip of ESP32
pings, ``realism.HARDWARE_LATENCY_MEDIAN_S``) and a broker a few hops further away."""
JITTER_RANGE = (0.5, 2.0)
"""The latency's spread (the uniform jitter's half-width, default 5 ms), a factor of the
realism's: up to ±10 ms, most of ``twin://hardware``'s tail (its p95 is 15 ms above the
median: log-normal σ 0.65, ``realism.HARDWARE_LATENCY_SIGMA``)."""
SENSOR_NOISE_RANGE = (0.5, 2.0)
"""The encoder's and the arm ADC's noise, factors of the realism's (0.5 and 2 counts):
``twin://hardware`` doubles both (a magnet off centre, motor noise on the potentiometer);
half is a quieter unit. Identify measures a unit's to 25 %."""
LINK_MASS_RANGE = (0.9, 1.1)
"""Each quadruped body's mass, a factor of the model's: the torso's 0.62 kg is a sum of
estimates (printed frame ~0.15 kg, 2S LiPo ~0.07 kg, wiring ~0.15 kg beside the MG996R
sheet's 55 g per servo) and the printed links' masses follow the slicer's infill (the CAD's
40 %, ``cad/README.md``): ±10 % is an assumption."""
FOOT_FRICTION_RANGE = (0.7, 1.0)
"""The rubber feet's sliding friction, a factor of the model's 1.0, one draw for all four
feet (one floor): rubber on a hard floor 0.8-1.0 (``sim_models/quadruped/README.md``), down
to 0.7 for a dusty or polished one (an assumption)."""
IMU_BIAS_RANGE = (-0.04, 0.04)
"""IMU pitch and roll bias, offsets in rad: an IMU board mounted up to 2.3° off level, the
half-width of ``realism.CALIBRATION_ERROR_LIMITS`` (what a hand-assembled kit shows)."""


@dataclass(frozen=True)
class RandomKey:
    """What a ``[randomize]`` key draws and which twins have it."""

    robots: tuple[str, ...]
    """The twins that have the quantity."""
    quantity: str
    """What it is, for messages (``a mass``)."""
    per: str = "twin"
    """``twin``: one draw an episode; ``servo``: one per servo; ``link``: one per body."""
    offset: bool = False
    """Added to the realism's figure (rad) instead of multiplying it."""
    positive: bool = True
    """A factor of a physical figure (mass, torque, length...): its range must stay above 0
    (noise and latency factors may reach 0)."""
    realism: bool = False
    """It changes the TwinRealism field of the same name (the link and sensors); otherwise
    the twin's MuJoCo model."""


_BOTH = ("pendulum", "quadruped")
RANDOMIZE_KEYS: dict[str, RandomKey] = {
    "servo_torque": RandomKey(_BOTH, "a servo's torque", per="servo"),
    "servo_stiffness": RandomKey(_BOTH, "a servo's stiffness", per="servo"),
    "servo_damping": RandomKey(_BOTH, "a servo's damping", per="servo"),
    "pendulum_damping": RandomKey(("pendulum",), "a damping"),
    "pendulum_length": RandomKey(("pendulum",), "a length"),
    "tip_mass": RandomKey(("pendulum",), "a mass"),
    "link_mass": RandomKey(("quadruped",), "a mass", per="link"),
    "foot_friction": RandomKey(("quadruped",), "a friction"),
    "action_latency_s": RandomKey(_BOTH, "a latency", positive=False, realism=True),
    "action_jitter_s": RandomKey(_BOTH, "a jitter", positive=False, realism=True),
    "latency_sigma": RandomKey(_BOTH, "a spread", positive=False, realism=True),
    "observation_delay_s": RandomKey(_BOTH, "a delay", positive=False, realism=True),
    "encoder_noise_counts": RandomKey(("pendulum",), "a noise", positive=False, realism=True),
    "arm_noise_counts": RandomKey(_BOTH, "a noise", positive=False, realism=True),
    "imu_noise_rad": RandomKey(("quadruped",), "a noise", positive=False, realism=True),
    "imu_pitch_bias_rad": RandomKey(("quadruped",), "a bias", offset=True, realism=True),
    "imu_roll_bias_rad": RandomKey(("quadruped",), "a bias", offset=True, realism=True),
}
"""Every key a ``[randomize]`` table may hold, in the order the twin draws them."""

RANDOMIZED_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "pendulum": {
        "servo_torque": SERVO_TORQUE_RANGE,
        "servo_stiffness": SERVO_STIFFNESS_RANGE,
        "servo_damping": SERVO_DAMPING_RANGE,
        "pendulum_damping": PENDULUM_DAMPING_RANGE,
        "pendulum_length": PENDULUM_LENGTH_RANGE,
        "tip_mass": TIP_MASS_RANGE,
        "action_latency_s": LATENCY_RANGE,
        "action_jitter_s": JITTER_RANGE,
        "encoder_noise_counts": SENSOR_NOISE_RANGE,
        "arm_noise_counts": SENSOR_NOISE_RANGE,
    },
    "quadruped": {
        "servo_torque": SERVO_TORQUE_RANGE,
        "link_mass": LINK_MASS_RANGE,
        "foot_friction": FOOT_FRICTION_RANGE,
        "imu_pitch_bias_rad": IMU_BIAS_RANGE,
        "imu_roll_bias_rad": IMU_BIAS_RANGE,
    },
}
"""The ranges of ``twin://randomized``, per robot (the constants above give the sources)."""

DRAW_STREAM = 0x52414E44
"""The draws come from their own generator, spawned from the reset's seed with this key, so
the twin's noise and start state are those of the same seed without randomisation."""


@dataclass(frozen=True)
class RandomRange:
    """One key's range: each episode draws it uniformly from ``[low, high]``."""

    key: str
    """A key of :data:`RANDOMIZE_KEYS`."""
    low: float
    """Lowest draw (a factor of the realism's figure, or an offset in rad)."""
    high: float
    """Highest draw; ``low == high`` fixes the value."""

    def __post_init__(self) -> None:
        spec = RANDOMIZE_KEYS.get(self.key)
        if spec is None:
            raise ValueError(f"unknown randomize key {self.key!r}: use {', '.join(RANDOMIZE_KEYS)}")
        where = f"randomize.{self.key}"
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise ValueError(f"{where}: the range must be finite, got [{self.low}, {self.high}]")
        if self.low > self.high:
            raise ValueError(f"{where}: low {self.low} is above high {self.high}")
        if spec.offset:
            return
        if spec.positive and self.low <= 0.0:
            raise ValueError(
                f"{where}: {spec.quantity} cannot be negative or zero: the range is a factor "
                f"of the twin's own, got low {self.low}"
            )
        if self.low < 0.0:
            raise ValueError(
                f"{where}: {spec.quantity} cannot be negative: the range is a factor of the "
                f"twin's own, got low {self.low}"
            )


def ranges_of(table: Mapping[str, tuple[float, float]]) -> tuple[RandomRange, ...]:
    """Ranges from ``{key: (low, high)}``, in :data:`RANDOMIZE_KEYS` order."""
    ranges = [RandomRange(key, float(low), float(high)) for key, (low, high) in table.items()]
    return sorted_ranges(ranges)


def sorted_ranges(ranges: list[RandomRange] | tuple[RandomRange, ...]) -> tuple[RandomRange, ...]:
    order = list(RANDOMIZE_KEYS)
    return tuple(sorted(ranges, key=lambda r: order.index(r.key)))


def merged(base: tuple[RandomRange, ...], over: tuple[RandomRange, ...]) -> tuple[RandomRange, ...]:
    """``base``'s ranges with ``over``'s in place of any of the same key."""
    keys = {r.key for r in over}
    return sorted_ranges([r for r in base if r.key not in keys] + list(over))


def randomized_ranges(robot: str) -> tuple[RandomRange, ...]:
    """The ranges of ``twin://randomized`` for ``robot``."""
    if robot not in RANDOMIZED_RANGES:
        raise ValueError(
            f"twin://randomized has ranges for {', '.join(RANDOMIZED_RANGES)}, not {robot!r}"
        )
    return ranges_of(RANDOMIZED_RANGES[robot])


def check_ranges(ranges: tuple[RandomRange, ...], robot: str, figures: Mapping[str, float]) -> None:
    """ValueError for a range the ``robot``'s twin cannot apply: a key of the other robot,
    a key given twice, or a factor of a realism figure that is 0 or unused (``figures``: the
    realism's values of the ``realism`` keys), which would draw nothing."""
    seen: set[str] = set()
    for entry in ranges:
        key, spec = entry.key, RANDOMIZE_KEYS[entry.key]
        where = f"randomize.{key}"
        if key in seen:
            raise ValueError(f"{where}: given twice")
        seen.add(key)
        if robot not in spec.robots:
            theirs = [k for k, s in RANDOMIZE_KEYS.items() if robot in s.robots]
            raise ValueError(
                f"{where}: the {robot} has no such field (its keys: {', '.join(theirs)})"
            )
        if spec.realism and not spec.offset:
            _check_figure(where, key, figures)


def _check_figure(where: str, key: str, figures: Mapping[str, float]) -> None:
    if figures[key] == 0.0:
        raise ValueError(
            f"{where}: the twin's {key} is 0, so a factor of it stays 0; set it in [realism] "
            "or pick a base that has one"
        )
    if key == "action_jitter_s" and figures["latency_sigma"] > 0.0:
        raise ValueError(
            f"{where}: this twin's latency is log-normal (latency_sigma > 0), which has no "
            "uniform jitter; randomize latency_sigma instead"
        )


def draw(
    ranges: tuple[RandomRange, ...], rng: np.random.Generator, sizes: Mapping[str, int]
) -> dict[str, np.ndarray]:
    """One episode's draws: each key's values (``sizes[per]`` of them) from its range."""
    return {r.key: rng.uniform(r.low, r.high, sizes[RANDOMIZE_KEYS[r.key].per]) for r in ranges}


def labelled(
    draws: Mapping[str, np.ndarray], labels: Mapping[str, tuple[str, ...]]
) -> dict[str, float]:
    """The draws as ``info`` carries them: one float per key, or per ``key.servo`` /
    ``key.body`` where a key draws one per servo or body (``labels[per]`` names them; a
    single servo's key stands alone)."""
    flat: dict[str, float] = {}
    for key, values in draws.items():
        names = labels[RANDOMIZE_KEYS[key].per]
        if len(names) == 1:
            flat[key] = float(values[0])
            continue
        for name, value in zip(names, values, strict=True):
            flat[f"{key}.{name}"] = float(value)
    return flat


def episode_rng(seed: int) -> np.random.Generator:
    """The draws' generator for an episode reset with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(DRAW_STREAM,)))
