"""The quadruped board: filter and map the 8 servo actions, derive state, keep the robot safe.

The firmware mirrors this module line by line, so everything here is scalar arithmetic in
double precision, evaluated in the order written:

- **Action** (:meth:`QuadrupedMcu.on_action`, as soon as an action arrives): each of the 8
  values is clipped to [-1, 1], passed through that servo's exponential filter
  (``v ← v + α·(u − v)``), mapped to a joint angle ``home[i] + range[i]·v`` and clamped to
  ``[lower[i], upper[i]]``. A clamp raises JOINT_LIMIT and sets the filter state to the
  clamped value, ``(clamped − home[i]) / range[i]``, so the filter never winds up beyond a
  limit. While a halting condition is in force actions are acknowledged but not applied.
- **Tick** (:meth:`QuadrupedMcu.tick`, on the stream schedule): servo ADC counts become joint
  angles, ``home[i] + (2·counts/(N − 1) − 1)·feedback_half``; the calibrated IMU offsets are
  subtracted from pitch and roll. Yaw is the IMU yaw minus the
  reference captured at the first tick after :meth:`~QuadrupedMcu.stop_servos` or
  :meth:`~QuadrupedMcu.release_servos` (and minus the commanded heading), wrapped to
  (-π, π]; Δyaw is the wrapped change since the previous tick; Δd is the position change
  projected on the commanded heading, ``dx·cos(h) + dy·sin(h)`` with ``h`` = yaw reference
  + heading. The tick that captures the reference reports Δyaw = Δd = 0.
- **Safety** (every tick, in this priority):

  | flag | condition | servos |
  |---|---|---|
  | LOW_BATTERY | battery below ``battery_cutoff_v`` (clears at cut-off + hysteresis) | limp |
  | TILT | \\|pitch\\| or \\|roll\\| above ``tilt_limit_rad`` (the robot fell) | safe pose |
  | SERVO_STOP | the pause between episodes | home pose |
  | WATCHDOG | no action for ``watchdog_timeout_us`` | hold where they are |
  | JOINT_LIMIT | an action was clamped (reported once) | at the limit |

  Halting bits are evaluated afresh each tick (not latched): TILT stays raised while the
  robot lies on its side. On entering WATCHDOG or LOW_BATTERY, and while TILT holds, the
  filter states are set to what the servos are told to do (or, limp, to where they are),
  so actions resume without a jump.

The calibration record corrects each servo's mounting: the board glue turns a set point
(normalised, 0 = home) into the servo's command as ``servo_direction_i · set point /
servo_gain_i + servo_trim_i``, kept in [-1, 1] (``QuadrupedCalibration`` in firmware/lib;
the twin's ``install_calibration``), so everything here works in true joint angles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from robotkit.mcu.core import CommandWatchdog, ExponentialFilter, SafetyFlag
from robotkit.robots.quadruped import (
    BATTERY_CUTOFF_V,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    SERVO_ACTION_RANGE_RAD,
    SERVO_FEEDBACK_HALF_RAD,
    SERVO_HOME_RAD,
    TILT_LIMIT_RAD,
)

SERVO_COUNT = 8
"""All 8 LEDC PWM channels of the ESP32-S2 drive servos."""

FEEDBACK_ADC_COUNTS = 4096
"""Each servo's feedback potentiometer is read by a 12-bit ADC over its full travel."""

HALTING = SafetyFlag.LOW_BATTERY | SafetyFlag.TILT | SafetyFlag.SERVO_STOP | SafetyFlag.WATCHDOG
"""While any of these is raised, actions are not applied."""


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to (-π, π]."""
    wrapped = math.fmod(angle + math.pi, 2.0 * math.pi)
    if wrapped <= 0.0:
        wrapped += 2.0 * math.pi
    return wrapped - math.pi


@dataclass(frozen=True)
class QuadrupedMcuConfig:
    """Firmware settings of the quadruped board (the defaults are what it boots with).

    The per-servo tuples are in servo order (``robotkit.robots.quadruped.SERVO_NAMES``); a
    calibration file overrides them per unit.
    """

    filter_alpha: float = 0.5
    """Exponential action filter coefficient, applied once per received action."""
    servo_home_rad: tuple[float, ...] = SERVO_HOME_RAD
    """Joint angle at action 0 (the standing pose)."""
    servo_action_range_rad: tuple[float, ...] = SERVO_ACTION_RANGE_RAD
    """Joint angle change from action 0 to action ±1."""
    joint_lower_rad: tuple[float, ...] = JOINT_LOWER_RAD
    """Lowest set point ever commanded (clamp, JOINT_LIMIT)."""
    joint_upper_rad: tuple[float, ...] = JOINT_UPPER_RAD
    """Highest set point ever commanded (clamp, JOINT_LIMIT)."""
    safe_pose_rad: tuple[float, ...] = SERVO_HOME_RAD
    """Set points while TILT is raised: legs under the body, the pose it is picked up in."""
    feedback_counts: int = FEEDBACK_ADC_COUNTS
    """ADC counts over a servo's full feedback travel."""
    feedback_half_rad: float = SERVO_FEEDBACK_HALF_RAD
    """Half the feedback travel: counts 0 and N-1 read ``home ∓ feedback_half_rad``."""
    imu_pitch_offset_rad: float = 0.0
    """Pitch the IMU reads with the robot standing level; subtracted from every reading."""
    imu_roll_offset_rad: float = 0.0
    """Roll the IMU reads with the robot standing level; subtracted from every reading."""
    heading_rad: float = 0.0
    """Commanded heading, relative to where the robot faced at the episode's start."""
    tilt_limit_rad: float = TILT_LIMIT_RAD
    """Pitch or roll beyond this raises TILT."""
    battery_cutoff_v: float = BATTERY_CUTOFF_V
    """Below this battery voltage the servos go limp (LOW_BATTERY)."""
    battery_hysteresis_v: float = 0.2
    """LOW_BATTERY clears only once the voltage is back at cut-off + this."""
    watchdog_timeout_us: int = 500_000
    """No action for this long: the servos hold and WATCHDOG is raised."""

    def __post_init__(self) -> None:
        for name in (
            "servo_home_rad",
            "servo_action_range_rad",
            "joint_lower_rad",
            "joint_upper_rad",
            "safe_pose_rad",
        ):
            if len(getattr(self, name)) != SERVO_COUNT:
                raise ValueError(f"{name} needs {SERVO_COUNT} values, got {getattr(self, name)}")
        for lower, upper in zip(self.joint_lower_rad, self.joint_upper_rad, strict=True):
            if not lower < upper:
                raise ValueError(f"joint limits need lower < upper, got {lower}, {upper}")
        if any(r <= 0.0 for r in self.servo_action_range_rad):
            raise ValueError("servo action ranges must be positive")
        if self.feedback_counts < 16:
            raise ValueError("servo feedback resolution must be at least 16 counts")


@dataclass(frozen=True)
class QuadrupedTick:
    """What one stream tick produced."""

    observation: tuple[float, ...]
    """The observation in ``QUADRUPED`` layout (13 values)."""
    set_points_rad: tuple[float, ...]
    """Joint angle each servo is now told to hold (ignored by the servos while limp)."""
    limp: bool
    """True while the servos get no PWM (LOW_BATTERY)."""
    safety: SafetyFlag
    """Safety bits raised since the previous tick (or still in force)."""


@dataclass
class _Derivation:
    """What the tick remembers to form differences."""

    yaw_reference: float = 0.0
    yaw: float = 0.0
    x: float = 0.0
    y: float = 0.0
    rezero: bool = True


class QuadrupedMcu:
    """One quadruped board's logic, fed with raw readings and device time in µs."""

    def __init__(self, config: QuadrupedMcuConfig | None = None) -> None:
        self.config = config or QuadrupedMcuConfig()
        self.filters = [ExponentialFilter(self.config.filter_alpha) for _ in range(SERVO_COUNT)]
        self.watchdog = CommandWatchdog(self.config.watchdog_timeout_us)
        self.set_points = list(self.config.servo_home_rad)
        self.active = SafetyFlag.NONE  # halting conditions in force
        self.pending = SafetyFlag.NONE  # bits to report with the next observation
        self._derived = _Derivation()

    def set_filter_alpha(self, alpha: float) -> None:
        """CONFIGURE: every servo's filter takes this coefficient from now on."""
        for servo_filter in self.filters:
            servo_filter.alpha = alpha

    # -- mapping ---------------------------------------------------------------------------
    def to_joint(self, index: int, value: float) -> float:
        """Normalised servo value in [-1, 1] to a joint angle in rad (no clamp)."""
        cfg = self.config
        return cfg.servo_home_rad[index] + cfg.servo_action_range_rad[index] * value

    def to_normalised(self, index: int, angle: float) -> float:
        """Joint angle in rad to the normalised servo value (inverse of :meth:`to_joint`)."""
        cfg = self.config
        return (angle - cfg.servo_home_rad[index]) / cfg.servo_action_range_rad[index]

    def counts_to_joint(self, index: int, counts: int) -> float:
        """Feedback ADC counts of servo ``index`` to its joint angle in rad."""
        cfg = self.config
        half = cfg.feedback_half_rad
        return cfg.servo_home_rad[index] + (2.0 * counts / (cfg.feedback_counts - 1) - 1.0) * half

    def _clamped(self, index: int, angle: float) -> float:
        lower = self.config.joint_lower_rad[index]
        upper = self.config.joint_upper_rad[index]
        if angle < lower or angle > upper:
            self.pending |= SafetyFlag.JOINT_LIMIT
            return lower if angle < lower else upper
        return angle

    def _command(self, index: int, angle: float) -> None:
        """Set servo ``index`` to ``angle`` (clamped) and its filter state to match."""
        clamped = self._clamped(index, angle)
        self.set_points[index] = clamped
        self.filters[index].value = self.to_normalised(index, clamped)

    # -- actions ---------------------------------------------------------------------------
    def on_action(self, values: Sequence[float], now_us: int) -> tuple[float, ...]:
        """Apply a continuous action (8 values in [-1, 1]); returns the set points in rad."""
        if len(values) != SERVO_COUNT:
            raise ValueError(f"quadruped action needs {SERVO_COUNT} values, got {len(values)}")
        for value in values:
            if not math.isfinite(value):
                raise ValueError(f"action must be finite, got {list(values)}")
        self.watchdog.feed(now_us)
        self.active &= ~SafetyFlag.WATCHDOG
        if self.active & HALTING:
            return tuple(self.set_points)
        for index, value in enumerate(values):
            command = min(1.0, max(-1.0, float(value)))
            target = self.to_joint(index, self.filters[index].update(command))
            clamped = self._clamped(index, target)
            self.set_points[index] = clamped
            if clamped != target:
                self.filters[index].value = self.to_normalised(index, clamped)
        return tuple(self.set_points)

    # -- servo stop between episodes --------------------------------------------------------
    def stop_servos(self) -> tuple[float, ...]:
        """Start the pause between episodes: the servos hold the home (standing) pose."""
        self.active |= SafetyFlag.SERVO_STOP
        for index in range(SERVO_COUNT):
            self._command(index, self.config.servo_home_rad[index])
        self._derived.rezero = True
        return tuple(self.set_points)

    def release_servos(self, now_us: int) -> None:
        """End the pause: actions apply again, from the held pose; yaw and Δd start afresh
        at the next tick. Releasing counts as hearing from the host (watchdog fed)."""
        self.active &= ~SafetyFlag.SERVO_STOP
        self.watchdog.feed(now_us)
        self._derived.rezero = True

    # -- sensing and safety -----------------------------------------------------------------
    def _derive(self, yaw_imu: float, x: float, y: float) -> tuple[float, float, float]:
        """(yaw, Δyaw, Δd) from the IMU yaw and the position source."""
        state = self._derived
        if state.rezero:
            state.yaw_reference = yaw_imu
            state.yaw = wrap_angle(-self.config.heading_rad)  # so this tick's Δyaw is 0
            state.x = x
            state.y = y
            state.rezero = False
        yaw = wrap_angle(yaw_imu - state.yaw_reference - self.config.heading_rad)
        yaw_delta = wrap_angle(yaw - state.yaw)
        heading = state.yaw_reference + self.config.heading_rad
        distance_delta = (x - state.x) * math.cos(heading) + (y - state.y) * math.sin(heading)
        state.yaw = yaw
        state.x = x
        state.y = y
        return yaw, yaw_delta, distance_delta

    def tick(
        self,
        now_us: int,
        servo_counts: Sequence[int],
        yaw: float,
        pitch: float,
        roll: float,
        x: float,
        y: float,
        battery_v: float,
    ) -> QuadrupedTick:
        """One stream tick from raw readings: 8 feedback ADC counts, the IMU's yaw, pitch and
        roll (rad), the position source's x, y (m) and the battery voltage (V)."""
        if len(servo_counts) != SERVO_COUNT:
            raise ValueError(f"need {SERVO_COUNT} servo readings, got {len(servo_counts)}")
        cfg = self.config
        pitch = pitch - cfg.imu_pitch_offset_rad
        roll = roll - cfg.imu_roll_offset_rad
        joints = [self.counts_to_joint(i, c) for i, c in enumerate(servo_counts)]
        yaw_rel, yaw_delta, distance_delta = self._derive(yaw, x, y)

        newly = SafetyFlag.NONE
        battery_limit = cfg.battery_cutoff_v
        if self.active & SafetyFlag.LOW_BATTERY:
            battery_limit += cfg.battery_hysteresis_v
        if not battery_v >= battery_limit:  # a NaN reading trips too
            newly |= SafetyFlag.LOW_BATTERY
        if not (abs(pitch) <= cfg.tilt_limit_rad and abs(roll) <= cfg.tilt_limit_rad):
            newly |= SafetyFlag.TILT  # a NaN reading (failed IMU read) trips too
        if self.watchdog.expired(now_us) and not self.active & SafetyFlag.SERVO_STOP:
            newly |= SafetyFlag.WATCHDOG
        previous = self.active
        self.active = (self.active & SafetyFlag.SERVO_STOP) | newly

        limp = bool(self.active & SafetyFlag.LOW_BATTERY)
        if limp:
            if not previous & SafetyFlag.LOW_BATTERY:
                for index in range(SERVO_COUNT):
                    self._command(index, joints[index])
        elif self.active & SafetyFlag.TILT:
            for index in range(SERVO_COUNT):
                self._command(index, cfg.safe_pose_rad[index])
        elif self.active & SafetyFlag.SERVO_STOP:
            pass  # stop_servos() already set the home pose
        elif self.active & SafetyFlag.WATCHDOG and not previous & SafetyFlag.WATCHDOG:
            for index in range(SERVO_COUNT):
                self._command(index, joints[index])

        reported = self.pending | self.active
        self.pending = SafetyFlag.NONE
        observation = (*joints, yaw_rel, pitch, roll, yaw_delta, distance_delta)
        return QuadrupedTick(observation, tuple(self.set_points), limp, reported)


__all__ = [
    "FEEDBACK_ADC_COUNTS",
    "HALTING",
    "SERVO_COUNT",
    "QuadrupedMcu",
    "QuadrupedMcuConfig",
    "QuadrupedTick",
    "wrap_angle",
]
