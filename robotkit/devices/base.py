"""What a device is: anything that takes actions and streams observations as a board does."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from robotkit.mcu.core import SafetyFlag
from robotkit.robots.base import RobotSpec

Action = np.ndarray | int
"""A continuous action (float32 array in [-1, 1]) or a discrete action index."""


class DeviceError(RuntimeError):
    """A device misbehaved or could not be reached."""


class DeviceTimeout(DeviceError):  # noqa: N818 - the name is a public contract
    """The device went silent (no observation in time, or the broker was lost)."""


class DeviceUnreachable(DeviceTimeout):
    """The link to the device could not be opened (the broker is down, it did not answer):
    like a silent device, it may come back. A refusal (credentials, another robot) is a
    plain :class:`DeviceError`: waiting does not mend it."""


@dataclass(frozen=True)
class Reading:
    """One observation message, as the MCU sends it."""

    observation: np.ndarray
    """Observation vector (float32) in the robot spec's layout."""
    device_time_us: int
    """The MCU's clock when it sampled the sensors."""
    seq: int
    """Sequence number of this observation."""
    ack_seq: int
    """Sequence number of the last action the MCU applied (-1: none yet)."""
    safety: SafetyFlag
    """Safety bits raised since the previous observation (or still in force)."""
    timing: dict[str, float] = field(default_factory=dict)
    """Transport figures for ``info`` (latency, missed deadlines...); empty for the twin."""


@runtime_checkable
class Device(Protocol):
    """The interface every device offers to the envs (twin, MQTT board, serial board)."""

    spec: RobotSpec
    discrete: bool

    def reset(self, seed: int | None = None) -> Reading:
        """Start an episode: stop the servos for the pause, then return the first reading."""
        ...

    def step(self, action: Action) -> Reading:
        """Send one action; return the first reading that acknowledges it."""
        ...

    def close(self) -> None:
        """Safe-stop the robot and release the connection."""
        ...
