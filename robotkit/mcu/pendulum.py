"""The pendulum board: derive state, run the safety loop, filter the action.

The firmware applies an action as soon as it arrives (:meth:`PendulumMcu.on_action`) and
samples, derives and publishes on its own stream tick (:meth:`PendulumMcu.tick`). Safety
bits raised in between are reported with the next observation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from robotkit.mcu.core import (
    CommandWatchdog,
    ExponentialFilter,
    SafetyFlag,
    apply_discrete_action,
    counts_to_angle,
    wrapped_count_delta,
)
from robotkit.robots.pendulum import (
    ARM_RANGE_RAD,
    ARM_SOFT_LIMIT,
    ENCODER_COUNTS,
    PENDULUM,
    SPIN_LIMIT_REV_S,
)

ARM_ADC_COUNTS = 4096
"""The servo's feedback potentiometer is read by a 12-bit ADC over its full travel."""

HALTING = SafetyFlag.SPIN | SafetyFlag.WATCHDOG | SafetyFlag.SERVO_STOP
"""While any of these is raised, actions are not applied and the servo holds."""


@dataclass(frozen=True)
class PendulumMcuConfig:
    """Firmware settings of the pendulum board (the defaults are what it boots with)."""

    filter_alpha: float = 0.5
    """Exponential action filter coefficient, applied once per received action."""
    encoder_counts: int = ENCODER_COUNTS
    """Counts per revolution of the pendulum encoder."""
    arm_counts: int = ARM_ADC_COUNTS
    """ADC counts over the servo's full travel (2 · ARM_RANGE_RAD)."""
    arm_soft_limit: float = ARM_SOFT_LIMIT
    """Normalised servo command at which the safety loop halts the servo (end positions)."""
    spin_limit_rev_s: float = SPIN_LIMIT_REV_S
    """The servo halts while |ω| is at or above this."""
    watchdog_timeout_us: int = 500_000
    """No action for this long: the servo holds and the WATCHDOG flag is raised."""
    command_deltas: tuple[float, ...] = field(default_factory=lambda: PENDULUM.discrete_steps)
    """The discrete action table: each action's command step (the host's ACTION_TABLE; a
    board boots with the kit's, ``PENDULUM.discrete_steps``)."""

    def __post_init__(self) -> None:
        check_command_deltas(self.command_deltas)
        steps = tuple(float(delta) for delta in self.command_deltas)  # a list from JSON too
        object.__setattr__(self, "command_deltas", steps)


def check_command_deltas(deltas: tuple[float, ...]) -> None:
    """ValueError unless ``deltas`` holds one finite step in [-1, 1] per discrete action."""
    expected = len(PENDULUM.discrete_actions)
    if len(deltas) != expected:
        raise ValueError(f"the discrete table has {expected} actions, got {len(deltas)} steps")
    for delta in deltas:
        if not (math.isfinite(delta) and -1.0 <= delta <= 1.0):
            raise ValueError(f"a command step must be finite and in [-1, 1], got {delta}")


@dataclass(frozen=True)
class PendulumTick:
    """What one stream tick produced."""

    observation: tuple[float, ...]
    """The observation in ``PENDULUM`` layout."""
    servo_command: float
    """Normalised servo set point now applied, in [-1, 1]."""
    safety: SafetyFlag
    """Safety bits raised since the previous tick (or still in force)."""


# Plain-int copies of the bits: IntFlag arithmetic costs microseconds per operation, and the
# twin runs this code every control step.
_ARM_LIMIT = int(SafetyFlag.ARM_LIMIT)
_SPIN = int(SafetyFlag.SPIN)
_WATCHDOG = int(SafetyFlag.WATCHDOG)
_SERVO_STOP = int(SafetyFlag.SERVO_STOP)
_HALTING = int(HALTING)


class PendulumMcu:
    """One pendulum board's logic, fed with raw readings and device time in µs.

    ``active`` (halting conditions in force) and ``pending`` (bits to report with the next
    observation) hold :class:`SafetyFlag` bits as plain ints.
    """

    def __init__(self, config: PendulumMcuConfig | None = None) -> None:
        self.config = config or PendulumMcuConfig()
        self.filter = ExponentialFilter(self.config.filter_alpha)
        self.watchdog = CommandWatchdog(self.config.watchdog_timeout_us)
        self.raw_command = 0.0
        self.active = 0
        self.pending = 0
        self._previous: tuple[int, int, int] | None = None  # (time µs, encoder, arm counts)

    def set_filter_alpha(self, alpha: float) -> None:
        """CONFIGURE: the action filter takes this coefficient from now on."""
        self.filter.alpha = alpha

    # -- actions -------------------------------------------------------------------------
    def on_action(self, value: float, now_us: int) -> float:
        """Apply a continuous action in [-1, 1]; returns the servo set point."""
        if not math.isfinite(value):
            raise ValueError(f"action must be finite, got {value}")
        self.watchdog.feed(now_us)
        self.active &= ~_WATCHDOG
        if self.active & _HALTING:
            return self.filter.value
        self.raw_command = min(1.0, max(-1.0, value))
        return self._filtered_set_point()

    def on_discrete_action(self, index: int, now_us: int) -> float:
        """Apply one of the discrete actions (index into the table); returns the set point."""
        table = self.config.command_deltas
        if not 0 <= index < len(table):
            raise ValueError(f"discrete action must be 0..{len(table) - 1}, got {index}")
        return self.on_action(apply_discrete_action(self.raw_command, table[index]), now_us)

    def _filtered_set_point(self) -> float:
        value = self.filter.update(self.raw_command)
        limit = self.config.arm_soft_limit
        if abs(value) > limit:
            self.pending |= _ARM_LIMIT
            self.filter.value = math.copysign(limit, value)
            self.raw_command = self.filter.value
        return self.filter.value

    # -- servo stop between episodes -----------------------------------------------------
    def stop_servo(self, arm: int) -> float:
        """Stop the servo where the arm is now (the pause between episodes)."""
        self.active |= _SERVO_STOP
        return self._hold_at(arm)

    def release_servo(self, now_us: int) -> None:
        """End the pause: actions apply again, starting from the held set point.

        Releasing counts as hearing from the host, so the watchdog starts afresh.
        """
        self.active &= ~_SERVO_STOP
        self.raw_command = self.filter.value
        self.watchdog.feed(now_us)

    def _hold_at(self, arm: int) -> float:
        """Hold the servo where the arm is, but never beyond the soft limit: a set point
        outside ±arm_soft_limit is never commanded, whatever raised the halt."""
        value = self.arm_counts_to_angle(arm) / ARM_RANGE_RAD
        limit = self.config.arm_soft_limit
        if abs(value) > limit:
            self.pending |= _ARM_LIMIT
            value = math.copysign(limit, value)
        self.filter.value = value
        self.raw_command = value
        return value

    # -- sensing -------------------------------------------------------------------------
    def arm_counts_to_angle(self, counts: int) -> float:
        """ADC count (clamped to the ADC's range) to the arm angle in rad, 0 = centre."""
        full = self.config.arm_counts - 1
        counts = min(full, max(0, counts))
        return (counts / full * 2.0 - 1.0) * ARM_RANGE_RAD

    def derive(self, now_us: int, encoder: int, arm: int) -> tuple[float, float]:
        """Velocities (rev/s, rad/s) from the change since the previous tick over measured time.

        Integer counts and µs are combined before the one division, so the result is
        correctly rounded and the firmware (double precision, same order) gets the same
        bits: a spin of exactly 2 rev/s is exactly 2.0 on both sides. The first tick, and a
        tick whose time did not advance, derive zero velocities.
        """
        full = self.config.arm_counts - 1
        arm = min(full, max(0, arm))
        previous = self._previous
        self._previous = (now_us, encoder, arm)
        if previous is None or now_us <= previous[0]:
            return 0.0, 0.0
        dt_us = now_us - previous[0]
        counts = self.config.encoder_counts
        delta = wrapped_count_delta(previous[1], encoder, counts)
        pendulum_rev_s = delta * 1_000_000 / (counts * dt_us)
        arm_rad_s = (arm - previous[2]) * (2.0 * ARM_RANGE_RAD) * 1_000_000 / (full * dt_us)
        return pendulum_rev_s, arm_rad_s

    def tick(self, now_us: int, encoder: int, arm: int) -> PendulumTick:
        """One stream tick from raw readings (encoder count, arm ADC count)."""
        pendulum_rev_s, arm_rad_s = self.derive(now_us, encoder, arm)
        newly_halted = 0
        if abs(pendulum_rev_s) >= self.config.spin_limit_rev_s:
            newly_halted |= _SPIN
        if self.watchdog.expired(now_us) and not self.active & _SERVO_STOP:
            newly_halted |= _WATCHDOG
        was_halted = bool(self.active & _HALTING)
        self.active = (self.active & _SERVO_STOP) | newly_halted
        if newly_halted and not was_halted:
            self._hold_at(arm)
        reported = SafetyFlag(self.pending | self.active)
        self.pending = 0
        theta = counts_to_angle(encoder, self.config.encoder_counts)
        observation = (
            math.cos(theta),
            math.sin(theta),
            pendulum_rev_s,
            self.arm_counts_to_angle(arm),
            arm_rad_s,
            self.filter.value,
        )
        return PendulumTick(observation, self.filter.value, reported)
