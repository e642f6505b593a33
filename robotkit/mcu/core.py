"""Robot-independent MCU building blocks (mirrored in ``firmware/lib/``)."""

from __future__ import annotations

import enum
import math


class SafetyFlag(enum.IntFlag):
    """Bits of the safety byte every observation carries (same bits in the firmware)."""

    NONE = 0
    ARM_LIMIT = 1 << 0
    """Pendulum: the arm reached an end position; the servo halts there."""
    SPIN = 1 << 1
    """Pendulum: the pendulum spins at 2 rev/s or more; the servo halts."""
    WATCHDOG = 1 << 2
    """No action arrived within the watchdog timeout; the servos hold."""
    JOINT_LIMIT = 1 << 3
    """Quadruped: a commanded joint position was clamped to its limit."""
    TILT = 1 << 4
    """Quadruped: pitch or roll beyond the tilt limit (fallen); servos go to the safe pose."""
    LOW_BATTERY = 1 << 5
    """Quadruped: battery voltage below the cut-off; servos go limp."""
    SERVO_STOP = 1 << 6
    """The servos are stopped between episodes (the 2 s pause)."""


class ExponentialFilter:
    """y ← y + α·(u − y): limits how fast the commanded servo position can move.

    α = 1 passes the command through; smaller α smooths more. The filter runs once per
    applied action (not per stream tick), so its time constant is about ``control period / α``
    for small α. The firmware computes in double precision in the same order, so both sides
    give the same bits.
    """

    def __init__(self, alpha: float, initial: float = 0.0) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"filter alpha must lie in (0, 1], got {alpha}")
        self.alpha = alpha
        self.value = initial

    def update(self, command: float) -> float:
        self.value += self.alpha * (command - self.value)
        return self.value

    def reset(self, value: float = 0.0) -> None:
        self.value = value


class CommandWatchdog:
    """Trips when no action has arrived for ``timeout_us`` of device time."""

    def __init__(self, timeout_us: int) -> None:
        if timeout_us <= 0:
            raise ValueError(f"watchdog timeout must be positive, got {timeout_us} µs")
        self.timeout_us = timeout_us
        self.last_feed_us: int | None = None

    def feed(self, now_us: int) -> None:
        self.last_feed_us = now_us

    def expired(self, now_us: int) -> bool:
        """True once an action is overdue: strictly more than ``timeout_us`` since the last
        feed. Never before the first action arrived, never while time runs backwards."""
        if self.last_feed_us is None:
            return False
        return now_us - self.last_feed_us > self.timeout_us


def wrapped_count_delta(previous: int, current: int, counts_per_rev: int) -> int:
    """Shortest signed difference between two absolute-encoder readings (wrap-around)."""
    delta = (current - previous) % counts_per_rev
    if delta > counts_per_rev // 2:
        delta -= counts_per_rev
    return delta


def counts_to_angle(count: int, counts_per_rev: int) -> float:
    """Encoder count to an angle in rad, wrapped to (-π, π]."""
    angle = (count % counts_per_rev) * (2.0 * math.pi / counts_per_rev)
    return angle - 2.0 * math.pi if angle > math.pi else angle


def apply_discrete_action(command: float, delta: float) -> float:
    """A discrete action moves the (unfiltered) command by ``delta``, kept within [-1, 1]."""
    return min(1.0, max(-1.0, command + delta))


class StreamScheduler:
    """When the next observation is due: every ``period_us`` of device time, never in bursts.

    A tick that comes a little late keeps the stream's phase (the next slot stays where it
    was); one that comes a whole period or more late skips the missed slots, counts them in
    ``missed`` and restarts the phase from now, so a stall never turns into a burst.
    """

    def __init__(self, period_us: int) -> None:
        if period_us <= 0:
            raise ValueError(f"stream period must be positive, got {period_us} µs")
        self.period_us = period_us
        self.next_due_us: int | None = None
        self.missed = 0

    def due(self, now_us: int) -> bool:
        """True when an observation should go out now (and books the next slot)."""
        if self.next_due_us is None:
            self.next_due_us = now_us + self.period_us
            return True
        if now_us < self.next_due_us:
            return False
        self.next_due_us += self.period_us
        if self.next_due_us <= now_us:
            self.missed += (now_us - self.next_due_us) // self.period_us + 1
            self.next_due_us = now_us + self.period_us
        return True

    def reset(self) -> None:
        self.next_due_us = None
