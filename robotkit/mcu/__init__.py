"""The MCU's semantics in Python: what the firmware in ``firmware/lib/`` does, for the twin.

State derivation, the exponential action filter, the safety loop, the command watchdog and
the discrete action table exist twice: in C++ on the board and here, in the twin's virtual
MCU. Both must pass the shared test vectors; neither alone is the spec.
"""

from robotkit.mcu.core import (
    CommandWatchdog,
    ExponentialFilter,
    SafetyFlag,
    StreamScheduler,
    apply_discrete_action,
    counts_to_angle,
    wrapped_count_delta,
)
from robotkit.mcu.pendulum import HALTING, PendulumMcu, PendulumMcuConfig, PendulumTick

__all__ = [
    "HALTING",
    "CommandWatchdog",
    "ExponentialFilter",
    "PendulumMcu",
    "PendulumMcuConfig",
    "PendulumTick",
    "SafetyFlag",
    "StreamScheduler",
    "apply_discrete_action",
    "counts_to_angle",
    "wrapped_count_delta",
]
