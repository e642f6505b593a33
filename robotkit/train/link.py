"""The env of a run's device, reopened when the device goes silent (riding through faults).

On a real robot a run lasts hours over WiFi and MQTT: a router or broker restart, or a
board that browns out and reboots, must not end it. When a step or a reset raises
:class:`~robotkit.devices.DeviceTimeout` the board has already stopped its servos (its
watchdog) and the remote device has sent a best-effort ``SAFE_STOP``. The trainer then
keeps the interrupted episode's transitions (none is bootstrapped across the gap: the next
episode starts on a new replay row) and asks :meth:`DeviceLink.ride_through` for a new
episode: the old env is closed and a new one opened (a new connection, a new handshake, so
a rebooted board is met afresh) and reset, retrying with backoff for up to
``TrainConfig.device_patience_s``. Past it the fault is raised, and the trainer stops as
before, checkpoint saved. Every fault is a row of the run's ``faults.csv``.

A refusal (wrong credentials, another robot answering) is not retried: waiting does not
mend it, and it ends the run with its own message.
"""

from __future__ import annotations

import contextlib
import csv
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from robotkit.devices import DeviceError, DeviceTimeout
from robotkit.errors import first_line

logger = logging.getLogger(__name__)

FIRST_RETRY_S = 0.5
"""The first wait before reopening the device; each failed try doubles it."""
MAX_RETRY_S = 8.0
"""The longest wait between two tries."""
FAULT_COLUMNS = ("steps", "time_s", "downtime_s", "tries", "outcome", "error")
"""Columns of ``faults.csv``: the run's step at the fault, the run's clock, the seconds
until the device was back (or given up on), the reopen tries, ``resumed``, ``gave up`` or
``refused`` (the device answered as another robot, or the broker refused the login)."""


def faults_ridden_through(fault_log: Path) -> tuple[int, float]:
    """The ``resumed`` rows of a run's ``faults.csv`` and their downtime (0, 0.0 if none)."""
    if not fault_log.is_file():
        return 0, 0.0
    faults, downtime_s = 0, 0.0
    with fault_log.open(newline="") as handle:
        for row in csv.DictReader(handle):
            if row.get("outcome") != "resumed":
                continue  # a row the crash of a session cut in half ends in no outcome
            faults += 1
            with contextlib.suppress(TypeError, ValueError):
                downtime_s += float(row["downtime_s"])
    return faults, downtime_s


class DeviceLink:
    """The live env of a run (``env``), reopened by :meth:`ride_through` after a fault."""

    def __init__(
        self,
        open_env: Callable[[], gym.Env[Any, Any]],
        patience_s: float,
        fault_log: Path,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.open_env = open_env
        self.patience_s = patience_s
        self.fault_log = fault_log
        self.sleep = sleep
        self.env = open_env()
        self.faults, self.downtime_s = faults_ridden_through(fault_log)
        """Faults ridden through in the run (earlier sessions' included: ``faults.csv``),
        and the seconds spent waiting for the device in them."""
        self.last_downtime_s, self.last_tries = 0.0, 0
        """The wait and the reopen tries of the last fault ridden through."""

    def ride_through(
        self, fault: DeviceTimeout, step: int, run_time_s: float
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The device went silent at ``step``: reopen it and start an episode; its first
        observation and info. Raises ``fault`` (with the wait added) past the patience."""
        started = time.monotonic()
        if self.patience_s > 0:
            logger.warning(
                "the device went silent at step %d (%s); waiting up to %g s for it",
                step,
                fault,
                self.patience_s,
            )
        with contextlib.suppress(Exception):  # the link is broken: closing may fail too
            self.env.close()
        delay, tries, last_error = FIRST_RETRY_S, 0, fault
        while True:
            waited = time.monotonic() - started
            if waited >= self.patience_s:
                self._record(step, run_time_s, waited, tries, "gave up", last_error)
                raise DeviceTimeout(
                    f"{fault}; not back within --device-patience {self.patience_s:g} s "
                    f"({tries} tries, last: {last_error})"
                ) from fault
            self.sleep(min(delay, self.patience_s - waited))
            delay = min(2 * delay, MAX_RETRY_S)
            tries += 1
            try:
                self.env = self.open_env()
                observation, info = self.env.reset()
            except DeviceTimeout as error:  # still silent or unreachable
                last_error = error
                with contextlib.suppress(Exception):
                    self.env.close()
                continue
            except DeviceError as error:  # a refusal: another robot, credentials; not retried
                self._record(step, run_time_s, time.monotonic() - started, tries, "refused", error)
                raise
            waited = time.monotonic() - started
            self.faults += 1
            self.downtime_s += waited
            self.last_downtime_s, self.last_tries = waited, tries
            self._record(step, run_time_s, waited, tries, "resumed", fault)
            logger.warning("the device is back after %.1f s; training goes on", waited)
            return observation, info

    def _record(
        self, step: int, run_time_s: float, waited: float, tries: int, outcome: str, error: Any
    ) -> None:
        new = not self.fault_log.exists()
        with self.fault_log.open("a", newline="") as handle:
            writer = csv.writer(handle)
            if new:
                writer.writerow(FAULT_COLUMNS)
            message = first_line(error)
            writer.writerow([step, f"{run_time_s:.3f}", f"{waited:.3f}", tries, outcome, message])

    def close(self) -> None:
        self.env.close()
