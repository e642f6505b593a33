"""The trainer's own handlers, on the callback interface users get: evaluation, checkpoints
and the progress line. The loop only collects and trains (``robotkit.train.loop``); these see
each step before the user's callbacks do, so a user's ``on_step`` finds that step's
evaluation and checkpoint done.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from robotkit.train.callbacks import Callback

if TYPE_CHECKING:  # the loop imports this module; it only needs the types
    import gymnasium as gym

    from robotkit.train.loop import Trainer, TrainResult

PROGRESS_EVERY_STEPS = 50
"""The progress line is looked at every this many steps (and shown at most once per
``progress_interval_s``)."""


@dataclass(frozen=True)
class Progress:
    """What the progress line shows."""

    step: int
    total: int
    last_return: float
    last_eval: float
    steps_per_s: float
    """Over the time since the previous report, not the session's average."""
    faults: int = 0
    """Device faults the run has ridden through (``robotkit.train.link``)."""
    downtime_s: float = 0.0
    """Seconds the run has waited for its device in them."""


class EvaluationOnRobot(NamedTuple):
    """How an evaluation between two episodes on a robot went."""

    completed: bool
    """False if the device's silence cut it short (it is not recorded)."""
    first: np.ndarray | None
    """The first observation of the device that reconnected during it, if one did."""


class Evaluations(Callback):
    """An evaluation every ``eval_interval`` steps: at once on the twin, on a separately
    seeded env of its own; on a robot, which has no second body, between two episodes
    (:meth:`between_episodes`)."""

    def __init__(self, open_env: Callable[[], gym.Env[Any, Any]]) -> None:
        self.open_env = open_env
        """Opens the twin's evaluation env (the trainer's ``make_env`` of its config)."""
        self.env: gym.Env[Any, Any] | None = None
        self.due = False

    def on_start(self, trainer: Trainer) -> None:
        if trainer.config.on_twin:
            self.env = self.open_env()

    def on_step(self, trainer: Trainer) -> bool | None:
        if trainer.step % trainer.config.eval_interval == 0:
            if self.env is not None:
                trainer._evaluate(self.env, trainer.run_time())
            else:
                self.due = True
        return None

    def between_episodes(self, trainer: Trainer) -> np.ndarray | None:
        """On a robot, the evaluation due, if one is: then the first observation of a
        device that reconnected during it, if one did. One that a fault cut short stays due
        and runs again between the next two episodes."""
        if not self.due:
            return None
        outcome = trainer._evaluate_on_robot(trainer.link, trainer.run_time())
        self.due = not outcome.completed
        return outcome.first

    def on_end(self, trainer: Trainer, result: TrainResult) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None


class Checkpoints(Callback):
    """A checkpoint every ``checkpoint_interval`` steps and at the run's last step."""

    def on_step(self, trainer: Trainer) -> bool | None:
        config = trainer.config
        if trainer.step % config.checkpoint_interval == 0 or trainer.step == config.steps:
            trainer.save_checkpoint()
        return None


class ProgressReport(Callback):
    """Hands a :class:`Progress` to ``show`` at most every ``interval_s`` (and at the end)."""

    def __init__(self, show: Callable[[Progress], None], interval_s: float) -> None:
        self.show = show
        self.interval_s = interval_s
        self._last = (time.perf_counter(), 0)

    def on_start(self, trainer: Trainer) -> None:
        self._last = (time.perf_counter(), trainer.step)

    def on_step(self, trainer: Trainer) -> bool | None:
        if trainer.step % PROGRESS_EVERY_STEPS:
            return None
        now, (then, then_step) = time.perf_counter(), self._last
        total = trainer.config.steps
        if now - then >= self.interval_s or trainer.step == total:
            rate = (trainer.step - then_step) / max(now - then, 1e-9)
            self._last = (now, trainer.step)
            last_eval, link = trainer.last_eval[0], trainer.link
            self.show(
                Progress(
                    trainer.step,
                    total,
                    trainer.last_return,
                    last_eval,
                    rate,
                    faults=link.faults,
                    downtime_s=link.downtime_s,
                )
            )
        return None


__all__ = ["Checkpoints", "EvaluationOnRobot", "Evaluations", "Progress", "ProgressReport"]
