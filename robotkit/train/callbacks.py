"""Callbacks: code of your own that the training loop calls at its step, episode and
evaluation boundaries, and that may stop the run.

Subclass :class:`Callback` and override the hooks you need. A hook that returns ``False``
stops the run after the current step, as in Stable-Baselines3: the trainer then saves a
checkpoint, so the run directory is complete and ``--resume`` continues it. ``None`` (no
return) carries on. ``on_step`` is called only on callbacks that override it, so the others
cost the 60 ms control loop nothing.

Ready ones:

- :class:`StopWhenSolved`: stop at the first evaluation that reaches the robot's solved
  return (``--stop-when-solved``);
- :class:`EvalVideo`: a video of an evaluation episode at each evaluation
  (``--eval-video``);
- :class:`CheckpointEvery`: extra checkpoints every so many steps or seconds;
- :class:`TensorBoardLogger`: TensorBoard event files under Stable-Baselines3's scalar
  names (``--tensorboard``; ``pip install 'robotkit[tensorboard]'``).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the loop imports this module; it only needs the types
    from robotkit.train.loop import Trainer, TrainResult


@dataclass(frozen=True)
class EpisodeEnd:
    """A finished training episode: what its ``metrics.csv`` row holds."""

    step: int
    """Env steps of the run so far, this episode's included."""
    episode: int
    episode_return: float
    length: int
    steps_per_s: float
    safety_trips: int
    mean_abs_delta_action: float
    losses: Mapping[str, float] = field(default_factory=dict)
    """The update rule's mean losses since the last episode (``critic_loss``, ``actor_loss``,
    ``q_loss``, ``alpha``: whichever it has; none during warm-up)."""
    randomized: Mapping[str, float] = field(default_factory=dict)
    """A randomised twin's draws for the episode (``info["randomized"]``; its row of
    ``draws.csv``), empty on any other device."""


@dataclass(frozen=True)
class Evaluation:
    """A finished evaluation (deterministic policy, ``eval_episodes`` episodes)."""

    step: int
    mean: float
    std: float
    returns: tuple[float, ...]
    first_seed: int
    """The seed of the evaluation's first reset (its first episode can be replayed)."""
    best: bool
    """Whether it is the best evaluation of the run so far (the best policy was saved)."""


@dataclass(frozen=True)
class DeviceFault:
    """The device went silent and came back: a fault the run rode through
    (``robotkit.train.link``); its ``metrics.csv`` row and its ``faults.csv`` row."""

    step: int
    """Env steps of the run when the device went silent."""
    during: str
    """What it cut short: ``episode`` (a training episode), ``reset`` or ``evaluation``."""
    interrupted_steps: int
    """Steps of the training episode it cut short: kept in replay (nothing bootstrapped
    across the gap), but without an episode row. An evaluation cut short is run again
    between the next two episodes."""
    downtime_s: float
    """Seconds until the device answered again."""
    tries: int
    """Reopen tries it took."""
    faults: int
    """Faults the run has ridden through, this one included (earlier sessions too)."""
    total_downtime_s: float
    """Seconds the run has waited for its device, this fault included."""


class Callback:
    """The hooks the trainer calls; each default does nothing."""

    def on_start(self, trainer: Trainer) -> None:
        """Before the first step of this session (``trainer.step`` is where it resumes)."""

    def on_step(self, trainer: Trainer) -> bool | None:
        """After each env step (and its update). ``False`` stops the run."""
        return None

    def on_episode(self, trainer: Trainer, episode: EpisodeEnd) -> bool | None:
        """After each training episode, once its metrics row is written."""
        return None

    def on_evaluation(self, trainer: Trainer, evaluation: Evaluation) -> bool | None:
        """After each evaluation, once its metrics row (and a new best policy) is written."""
        return None

    def on_fault(self, trainer: Trainer, fault: DeviceFault) -> bool | None:
        """After the device went silent and came back, once its metrics row is written."""
        return None

    def on_end(self, trainer: Trainer, result: TrainResult) -> None:
        """After the session's last step and checkpoint (also after a stop by a callback)."""


def overrides_on_step(callback: Callback) -> bool:
    return type(callback).on_step is not Callback.on_step


class StopWhenSolved(Callback):
    """Stop at the first evaluation whose mean reaches ``threshold`` (the robot's
    ``solved_return`` where not given: −200 on the pendulum)."""

    def __init__(self, threshold: float | None = None) -> None:
        self.threshold = threshold
        self.solved_at: int | None = None

    def on_start(self, trainer: Trainer) -> None:
        if self.threshold is None:
            solved = trainer.robot.solved_return
            if solved is None:
                raise ValueError(
                    f"{trainer.robot.name} defines no solved return; give StopWhenSolved a "
                    "threshold"
                )
            self.threshold = solved

    def on_evaluation(self, trainer: Trainer, evaluation: Evaluation) -> bool | None:
        assert self.threshold is not None
        if evaluation.mean >= self.threshold:
            self.solved_at = evaluation.step
            return False
        return None


class CheckpointEvery(Callback):
    """A checkpoint every ``steps`` env steps and/or every ``seconds`` of wall time, beside
    the run's own ``checkpoint_interval`` (a slow robot loses less to a crash)."""

    def __init__(self, steps: int | None = None, seconds: float | None = None) -> None:
        if steps is None and seconds is None:
            raise ValueError("CheckpointEvery needs steps, seconds or both")
        if (steps is not None and steps < 1) or (seconds is not None and seconds <= 0):
            raise ValueError("CheckpointEvery's steps and seconds must be positive")
        self.steps = steps
        self.seconds = seconds
        self.saved: list[int] = []
        self._last_time = time.monotonic()

    def on_start(self, trainer: Trainer) -> None:
        self._last_time = time.monotonic()

    def on_step(self, trainer: Trainer) -> bool | None:
        due = self.steps is not None and trainer.step % self.steps == 0
        now = time.monotonic()
        if self.seconds is not None and now - self._last_time >= self.seconds:
            due = True
        if due:
            trainer.save_checkpoint()
            self.saved.append(trainer.step)
            self._last_time = now
        return None


class EvalVideo(Callback):
    """At every ``every``-th evaluation, replay the evaluation's first episode on a twin
    that renders, and write it to ``folder/eval_step_XXXXXXXX.mp4`` (or ``suffix``).

    The twin is seeded as the evaluation's first reset, so the video shows the episode
    that was scored. Needs a twin device (a real robot is not rendered) and a video writer
    (``pip install 'robotkit[video]'``); both are checked at the start, not at the first
    evaluation."""

    def __init__(
        self, folder: Path, every: int = 1, suffix: str = ".mp4", max_steps: int | None = None
    ) -> None:
        if every < 1:
            raise ValueError("EvalVideo's every must be at least 1")
        self.folder = Path(folder)
        self.every = every
        self.suffix = suffix
        self.max_steps = max_steps
        self.written: list[Path] = []
        self._evaluations = 0
        self._env: Any = None

    def on_start(self, trainer: Trainer) -> None:
        from robotkit.train.episodes import make_env
        from robotkit.video import check_video_target

        if not trainer.config.on_twin:
            raise ValueError(
                f"evaluation videos render the twin; {trainer.config.device} is a robot"
            )
        check_video_target(self.folder / f"eval{self.suffix}")
        self._env = make_env(trainer.config, render_mode="rgb_array")

    def on_evaluation(self, trainer: Trainer, evaluation: Evaluation) -> bool | None:
        self._evaluations += 1
        if (self._evaluations - 1) % self.every:
            return None
        from robotkit.train.episodes import record_episode
        from robotkit.video import write_video

        frames = record_episode(trainer.policy, self._env, evaluation.first_seed, self.max_steps)
        path = self.folder / f"eval_step_{evaluation.step:08d}{self.suffix}"
        self.written.append(write_video(path, frames, self._env.metadata["render_fps"]))
        return None

    def on_end(self, trainer: Trainer, result: TrainResult) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


LOSS_SCALARS = {
    "critic_loss": "train/critic_loss",
    "actor_loss": "train/actor_loss",
    "q_loss": "train/loss",
    "alpha": "train/ent_coef",
}
"""robotkit's loss names -> Stable-Baselines3's TensorBoard tags."""

EPISODE_WINDOW = 100
"""``rollout/ep_rew_mean`` averages the last this many episodes, as SB3's does."""


class TensorBoardLogger(Callback):
    """TensorBoard event files in ``log_dir``, with Stable-Baselines3's scalar names:
    ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean`` (last 100 episodes),
    ``eval/mean_reward``, ``eval/std_reward``, ``train/critic_loss``, ``train/actor_loss``,
    ``train/loss`` (DQN), ``train/ent_coef`` (SAC), ``time/fps``, ``time/episodes``, and
    the robot's own ``rollout/safety_trips`` and ``rollout/mean_abs_delta_action``, and at
    each fault ridden through ``device/faults``, ``device/downtime_s``,
    ``device/total_downtime_s`` and ``device/interrupted_steps``.

    A resumed session purges the events past its checkpoint (those of the session that
    was cut off), as ``metrics.csv`` drops its rows past it."""

    def __init__(self, log_dir: Path) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as error:
            raise ImportError(
                "TensorBoard logging needs tensorboard: pip install 'robotkit[tensorboard]'"
            ) from error
        self._writer_class = SummaryWriter
        self.log_dir = Path(log_dir)
        self._writer: Any = None
        self._returns: deque[float] = deque(maxlen=EPISODE_WINDOW)
        self._lengths: deque[int] = deque(maxlen=EPISODE_WINDOW)
        self._start_step = 0
        self._start_time = time.perf_counter()

    def on_start(self, trainer: Trainer) -> None:
        self._writer = self._writer_class(
            str(self.log_dir), purge_step=trainer.step if trainer.step else None
        )
        self._start_step = trainer.step
        self._start_time = time.perf_counter()

    def on_episode(self, trainer: Trainer, episode: EpisodeEnd) -> bool | None:
        self._returns.append(episode.episode_return)
        self._lengths.append(episode.length)
        scalars = {
            "rollout/ep_rew_mean": sum(self._returns) / len(self._returns),
            "rollout/ep_len_mean": sum(self._lengths) / len(self._lengths),
            "rollout/safety_trips": float(episode.safety_trips),
            "rollout/mean_abs_delta_action": episode.mean_abs_delta_action,
            "time/fps": (episode.step - self._start_step)
            / max(time.perf_counter() - self._start_time, 1e-9),
            "time/episodes": float(episode.episode),
        }
        for name, value in episode.losses.items():
            if name in LOSS_SCALARS and not math.isnan(value):
                scalars[LOSS_SCALARS[name]] = value
        self._write(scalars, episode.step)
        return None

    def on_evaluation(self, trainer: Trainer, evaluation: Evaluation) -> bool | None:
        scalars = {"eval/mean_reward": evaluation.mean, "eval/std_reward": evaluation.std}
        self._write(scalars, evaluation.step)
        return None

    def on_fault(self, trainer: Trainer, fault: DeviceFault) -> bool | None:
        scalars = {
            "device/faults": float(fault.faults),
            "device/downtime_s": fault.downtime_s,
            "device/total_downtime_s": fault.total_downtime_s,
            "device/interrupted_steps": float(fault.interrupted_steps),
        }
        self._write(scalars, fault.step)
        return None

    def on_end(self, trainer: Trainer, result: TrainResult) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def _write(self, scalars: Mapping[str, float], step: int) -> None:
        for tag, value in scalars.items():
            self._writer.add_scalar(tag, value, step)
        self._writer.flush()
