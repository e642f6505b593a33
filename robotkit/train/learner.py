"""Gradient updates on a thread beside the control loop (for real robots).

On hardware the control period is fixed: an update that takes longer than what is left of a
period delays the next action and stretches the period (``bench/transport.py
--train-steps`` measures it). With a :class:`BackgroundLearner` the control loop only notes
that an update is owed and goes on acting; the thread runs the owed updates, and torch
releases the GIL inside its kernels, so acting and learning overlap.

What is shared and how: the replay is guarded by :attr:`BackgroundLearner.replay_lock`
(held briefly, for one ``add`` or one ``sample``); the agent's state by
:attr:`BackgroundLearner.agent_lock` (held for one update; the loop takes it to read the
losses and to checkpoint). The acting policy reads the actor's weights while an update may
be writing them, as asynchronous actor-learner systems do, so such a run is not
bit-reproducible; the twin therefore trains inline by default.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from robotkit.realtime import drop_to_ordinary


class BackgroundLearner:
    """Runs ``agent.update(replay.sample(...), step)`` for every update the loop owes."""

    def __init__(self, agent: Any, replay: Any, batch_size: int, rng: np.random.Generator) -> None:
        self.agent = agent
        self.replay = replay
        self.batch_size = batch_size
        self.rng = rng  # the learner's own generator: numpy generators are not shared
        self.replay_lock = threading.Lock()
        self.agent_lock = threading.Lock()
        self.updates_done = 0
        self._owed: list[int] = []  # the env step each owed update was asked for at
        self._busy = False
        self._stop = False
        self._error: BaseException | None = None
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="robotkit-learner", daemon=True)
        self._thread.start()

    def owe(self, step: int) -> None:
        """One more update is due (asked for at env step ``step``)."""
        self._raise_failure()
        with self._changed:
            self._owed.append(step)
            self._changed.notify_all()

    @property
    def backlog(self) -> int:
        """Updates owed and not yet started."""
        with self._changed:
            return len(self._owed)

    def drain(self) -> None:
        """Wait until every owed update is done (before a checkpoint, at the end)."""
        with self._changed:
            self._changed.wait_for(lambda: (not self._owed and not self._busy) or self._stop)
        self._raise_failure()

    def close(self) -> None:
        """Stop the thread after the update in progress (owed updates are dropped)."""
        with self._changed:
            self._stop = True
            self._changed.notify_all()
        self._thread.join()

    def _raise_failure(self) -> None:
        if self._error is not None:
            raise RuntimeError(f"the learner thread failed: {self._error}") from self._error

    def _run(self) -> None:
        drop_to_ordinary()  # inherited from a real-time control loop: updates stay ordinary
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._owed or self._stop)
                if self._stop:
                    return
                step = self._owed.pop(0)
                self._busy = True
            try:
                with self.replay_lock:
                    batch = self.replay.sample(self.batch_size, self.rng)
                with self.agent_lock:
                    self.agent.update(batch, step)
                self.updates_done += 1
            except BaseException as error:  # surfaced to the loop by owe()/drain()
                self._error = error
                with self._changed:
                    self._stop = True
                    self._busy = False
                    self._changed.notify_all()
                return
            with self._changed:
                self._busy = False
                self._changed.notify_all()
