"""Real-time scheduling for the thread that keeps a robot's control period.

On a real robot the host must answer each observation within the control period (60 ms for
the pendulum). On a busy host, an ordinary thread can wake late: the OS shares the cores
with whatever else is running, and other processes' bursts delay the next action. On
Linux, a thread under ``SCHED_RR`` runs ahead of every ordinary one. The kit puts the
control loop there (``robotkit train --control-priority N``,
``robotkit sim-device --priority N``), and the network threads it starts inherit it. The
learner thread puts itself back under ordinary scheduling, so gradient updates never hold
a core at real-time priority.

Linux only. It needs ``CAP_SYS_NICE`` (root) or an ``rtprio`` limit of at least N
(``ulimit -r``; ``/etc/security/limits.conf``). Anything else is a
:class:`RealtimeError` that says so: the control loop never falls back to ordinary
scheduling without saying it.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

HIGHEST_PRIORITY = 99
"""``SCHED_RR`` priorities run from 1 to this (Linux)."""
SUGGESTED_PRIORITY = 10
"""What the docs suggest: below the kernel's threaded interrupts (``SCHED_FIFO`` 50), so a
control loop never holds off the network card's interrupt it is waiting on."""


class RealtimeError(OSError):
    """The OS refused real-time scheduling, or has none (an OSError: what the OS allows)."""


def check_priority(priority: int) -> None:
    """ValueError unless ``priority`` is 0 (ordinary scheduling) or 1-99."""
    if not 0 <= priority <= HIGHEST_PRIORITY:
        raise ValueError(
            f"a real-time priority is 1-{HIGHEST_PRIORITY} (0: ordinary scheduling), got {priority}"
        )


def scheduling_policy() -> str:
    """The calling thread's scheduling: ``SCHED_RR``, ``SCHED_FIFO``, ``SCHED_OTHER``, ..."""
    if not hasattr(os, "sched_getscheduler"):
        return "unknown"
    policy = os.sched_getscheduler(0)
    names = {getattr(os, name, None): name for name in _POLICY_NAMES}
    return names.get(policy, str(policy))


_POLICY_NAMES = ("SCHED_OTHER", "SCHED_BATCH", "SCHED_IDLE", "SCHED_FIFO", "SCHED_RR")


def raise_to_realtime(priority: int) -> None:
    """Run the calling thread (and the threads it starts from now on) under ``SCHED_RR``
    at ``priority``; :class:`RealtimeError` naming the fix when the OS refuses."""
    check_priority(priority)
    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_RR"):
        raise RealtimeError("real-time scheduling (SCHED_RR) needs Linux")
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
    except PermissionError as error:
        raise RealtimeError(
            f"the OS refused real-time priority {priority} (SCHED_RR): it needs root "
            f"(CAP_SYS_NICE) or an rtprio limit of at least {priority} (ulimit -r; "
            "'rtprio' in /etc/security/limits.conf)"
        ) from error


def drop_to_ordinary() -> None:
    """Put the calling thread back under ordinary scheduling (``SCHED_OTHER``), if it runs
    under a real-time policy (a thread inherits its creator's)."""
    if not hasattr(os, "sched_setscheduler"):
        return
    if os.sched_getscheduler(0) in (getattr(os, "SCHED_RR", -1), getattr(os, "SCHED_FIFO", -1)):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@contextlib.contextmanager
def realtime(priority: int) -> Iterator[None]:
    """The calling thread under ``SCHED_RR`` at ``priority`` for the block (0: unchanged),
    its own scheduling restored after."""
    if priority == 0:
        yield
        return
    before = os.sched_getscheduler(0)
    before_param = os.sched_getparam(0)
    raise_to_realtime(priority)
    try:
        yield
    finally:
        os.sched_setscheduler(0, before, before_param)
