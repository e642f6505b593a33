"""The one environment loop every algorithm trains in (Algorithm 1 of the paper).

Per env step: encode the new observation once (the frozen encoder, or nothing), act
(random during warm-up, then the agent's exploration), step the env, store the feature row
in replay, and make one gradient update. Episodes, evaluations and checkpoints are counted
in env steps. The update rules live in ``robotkit.agents``; this file knows none of them.
"""

from __future__ import annotations

import contextlib
import logging
import math
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from robotkit.agents.encoder import GRUEncoder
from robotkit.agents.policy import build_policy
from robotkit.agents.registry import get_algo, make_agent
from robotkit.devices import DeviceError, DeviceTimeout
from robotkit.errors import first_line
from robotkit.realtime import realtime
from robotkit.robots import get_robot
from robotkit.train.callbacks import (
    Callback,
    DeviceFault,
    EpisodeEnd,
    Evaluation,
    overrides_on_step,
)
from robotkit.train.config import TrainConfig, check_discrete_steps
from robotkit.train.episodes import (
    EVAL_SEED_OFFSET,
    evaluate,
    make_env,
    record_episode,
    run_episode,
)
from robotkit.train.handlers import (
    Checkpoints,
    EvaluationOnRobot,
    Evaluations,
    Progress,
    ProgressReport,
)
from robotkit.train.init_from import init_source_run
from robotkit.train.learner import BackgroundLearner
from robotkit.train.link import DeviceLink
from robotkit.train.plan import RunPlan, plan_run
from robotkit.train.planner_seed import planner_episodes, planner_transitions
from robotkit.train.replay import ReplayBuffer
from robotkit.train.rundir import RunDir
from robotkit.train.speed import flush_denormals, tune_allocator
from robotkit.transitions import RecordedEpisode, is_transitions_folder, read_transitions

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainResult:
    """What a finished (or stopped) run reports."""

    run_dir: Path
    steps: int
    episodes: int
    last_eval_mean: float
    last_eval_std: float
    evaluations: tuple[tuple[int, float, float], ...]
    """(steps, eval mean, eval std) of this session's evaluations."""
    stopped_by: str | None = None
    """The class name of the callback that stopped the run early, if one did."""


@dataclass
class EpisodeTally:
    """The running totals of the episode being collected."""

    total: float = 0.0
    length: int = 0
    delta_sum: float = 0.0
    """Sum of mean |Δcommand| between successive steps."""
    previous_command: Any = None
    started_s: float = 0.0

    def restart(self) -> None:
        self.total, self.length, self.delta_sum = 0.0, 0, 0.0
        self.previous_command = None
        self.started_s = time.perf_counter()

    def add(self, reward: float, command: Any) -> None:
        if self.previous_command is not None:
            self.delta_sum += float(np.mean(np.abs(command - self.previous_command)))
        self.previous_command = command
        self.total += reward
        self.length += 1


class TrainingStopped(RuntimeError):  # noqa: N818 - it is not always an error
    """Training stopped early (device timeout, Ctrl-C) after saving a checkpoint."""

    def __init__(self, message: str, run_dir: Path, step: int) -> None:
        super().__init__(message)
        self.run_dir = run_dir
        self.step = step


def prepare_config(config: TrainConfig, run_dir: Path, resume: bool) -> tuple[TrainConfig, RunDir]:
    """The resolved config and its run directory, opened (``robotkit.train.plan``)."""
    plan = plan_run(config, run_dir, resume)
    return plan.config, plan.open()


class Collector:
    """The acting side of a session: actions (random in the warm-up, then the agent's
    exploration), the features the loop encodes and stores, the episode's tally.

    It encodes in numpy (``NumpyStepper``: the same features as the policy's torch encoder
    up to float32 rounding, at a third of the per-step cost)."""

    def __init__(self, trainer: Trainer, link: DeviceLink) -> None:
        self.trainer = trainer
        self.link = link
        policy = trainer.policy
        self.stepper = policy.encoder.numpy_stepper()
        self.obs_mean, self.obs_std = policy.obs_mean.numpy(), policy.obs_std.numpy()
        self.discrete = trainer.info.discrete
        self.command_deltas = np.array(trainer.robot.discrete_steps)
        self.to_env = trainer._env_action_map()
        learner = trainer.learner
        self.replay_lock: Any = (
            learner.replay_lock if learner is not None else contextlib.nullcontext()
        )
        self.agent_lock: Any = (
            learner.agent_lock if learner is not None else contextlib.nullcontext()
        )
        self.tally = EpisodeTally()
        self.feature = np.zeros(0, dtype=np.float32)
        """The encoded current observation (what the agent acts on and replay stores)."""
        self.state: tuple[np.ndarray, ...] = ()
        """The encoder's state; both are set by :meth:`start_episode`."""

    def _encode(self, observation: np.ndarray, state: tuple[np.ndarray, ...]) -> Any:
        return self.stepper.step((observation - self.obs_mean) / self.obs_std, state)

    def start_episode(self, seed: int | None = None, first: np.ndarray | None = None) -> None:
        """A new episode from ``first`` (where a reconnect left the device) or a reset."""
        trainer = self.trainer
        if first is None:
            first = trainer._reset(self.link, seed, trainer.run_time())
        trainer.agent.start_episode()
        self.feature, self.state = self._encode(first, self.stepper.initial_state())
        with self.replay_lock:
            trainer.replay.start_episode(self.feature)
        self.tally.restart()

    def act(self, explore: bool) -> Any:
        """The action at the current feature: the agent's exploration, or a random one."""
        trainer = self.trainer
        action: Any
        if explore:
            action = trainer.agent.explore(
                torch.from_numpy(self.feature).unsqueeze(0), trainer.step
            )
        elif self.discrete:
            action = int(trainer.rng.integers(trainer.policy.action_dim))
        else:
            low_high = trainer.rng.uniform(-1.0, 1.0, trainer.robot.action_dim)
            action = low_high.astype(np.float32)
        if not self.discrete:
            self.state = self.stepper.observe_action(self.state, action)
        return action

    def store(
        self, action: Any, observation: np.ndarray, reward: float, terminated: bool, end: bool
    ) -> None:
        """Encode ``observation`` and store the transition that led to it."""
        self.feature, self.state = self._encode(observation, self.state)
        with self.replay_lock:
            self.trainer.replay.add(action, reward, terminated, self.feature, end)
        self.tally.add(reward, self.command_deltas[action] if self.discrete else action)


class Trainer:
    """One training session of a run directory (new or resumed)."""

    def __init__(
        self,
        config: TrainConfig | RunPlan,
        run_dir: Path | None = None,
        resume: bool = False,
        progress: Callable[[Progress], None] | None = None,
        progress_interval_s: float = 1.0,
        callbacks: Sequence[Callback] = (),
    ) -> None:
        """A session of ``config`` in ``run_dir`` (planned here), or of a ``RunPlan``
        (``robotkit.train.plan``; then ``run_dir`` and ``resume`` are the plan's)."""
        if isinstance(config, RunPlan):
            plan = config
        else:
            assert run_dir is not None, "a TrainConfig needs its run_dir"
            plan = plan_run(config, run_dir, resume)
        resume = plan.resume
        self.config, self.run = plan.config, plan.open()
        self.created = not resume
        with self._discarded_if_it_fails():  # Ctrl-C or an error during set-up
            self._set_up(resume, progress, progress_interval_s, callbacks)

    def _set_up(
        self,
        resume: bool,
        progress: Callable[[Progress], None] | None,
        progress_interval_s: float,
        callbacks: Sequence[Callback],
    ) -> None:
        self.callbacks = tuple(callbacks)
        self.stopped_by: str | None = None
        self._clock: tuple[float, float] | None = None
        """(elapsed seconds before this session, its start on perf_counter) while training."""
        self.learner: BackgroundLearner | None = None
        self._handlers: tuple[Callback, ...] = ()
        """The trainer's own handlers (``robotkit.train.handlers``), set up per session."""
        c = self.config
        check_discrete_steps(c, str(self.run.path))  # a resumed run made with another table
        checkpoint = self.run.intact_checkpoint() if resume else None
        if resume and checkpoint is None:
            log.warning("%s has no checkpoint yet: starting it from step 0", self.run.path)
            self.run.truncate_metrics(0)
        torch.set_num_threads(c.torch_threads)
        if c.tune_allocator:
            tune_allocator()
        if c.flush_denormals:
            flush_denormals()
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)
        self.robot = get_robot(c.robot)
        self.info = get_algo(c.algo)
        self.progress = progress
        self.progress_interval_s = progress_interval_s

        encoder = self._encoder(checkpoint is not None)
        self.policy = build_policy(c, encoder=encoder, run_name=self.run.name)
        self.agent = make_agent(c, self.policy, self.rng)
        self.replay = ReplayBuffer(
            c.buffer_size,
            self.policy.encoder.feature_dim,
            self.policy.action_dim,
            self.info.discrete,
            n_step=c.n_step,
            gamma=c.gamma,
        )
        self.step = 0
        self.episode = 0
        self.resumes = 0
        self.last_return = math.nan
        self.last_eval = (math.nan, math.nan)
        self.evaluations: list[tuple[int, float, float]] = []
        self.elapsed_s = 0.0
        if checkpoint is not None:
            self._restore(checkpoint)
            return
        if c.init_from is not None:
            self._start_from(Path(c.init_from))
        if (seed := c.replay_seed()) is not None:
            self._seed_replay(self._seed_source(seed))

    # -- setup -----------------------------------------------------------------------------

    @contextlib.contextmanager
    def _discarded_if_it_fails(self) -> Iterator[None]:
        """A new run whose setup fails leaves no half-made folder behind to block a retry
        (a run that has a checkpoint is never touched)."""
        try:
            yield
        except BaseException:
            if self.created and not self.run.step_checkpoints():
                shutil.rmtree(self.run.path, ignore_errors=True)
            raise

    def _encoder(self, restoring: bool) -> GRUEncoder | None:
        if not self.info.encoder.startswith("gru"):
            return None
        if restoring or self.run.has_encoder():
            return self.run.load_encoder()
        # a fine-tuned run keeps its source's encoder; seeded transitions hold the seeding
        # run's encodings: adopt that encoder (both must then be one)
        adopted = [
            self._run_encoder(source, why)
            for source, why in (
                (self._init_source(), "--init-from"),
                (self._seed_run(), "--seed-replay"),
            )
            if source is not None
        ]
        if len({encoder.content_hash() for encoder in adopted}) > 1:
            raise ValueError(
                f"--init-from {self.config.init_from} and --seed-replay "
                f"{self.config.seed_replay} hold different GRU encoders; seed from the run "
                "the fine-tuning starts from, or from a rollout's transitions"
            )
        if adopted:
            encoder = adopted[0]
        else:
            policy = build_policy(self.config)
            assert isinstance(policy.encoder, GRUEncoder)
            encoder = policy.encoder
        self.run.save_encoder(encoder)
        return encoder

    def _run_encoder(self, source: RunDir, why: str) -> GRUEncoder:
        if not source.has_encoder():
            raise ValueError(
                f"{why} {source.path} has no GRU encoder to share with a {self.config.algo} run"
            )
        return source.load_encoder()

    def _init_source(self) -> RunDir | None:
        """The run whose checkpoint ``--init-from`` names, if any (the plan checked it)."""
        if self.config.init_from is None:
            return None
        return init_source_run(self.config.init_from, self.config.robot)

    def _seed_run(self) -> RunDir | None:
        """The run whose replay ``--seed-replay`` names, if it names a run."""
        seed_replay = self.config.replay_seed()
        if (
            seed_replay is None
            or planner_episodes(seed_replay) is not None
            or is_transitions_folder(Path(seed_replay))
        ):
            return None
        return RunDir.open(Path(seed_replay))

    def _start_from(self, checkpoint: Path) -> None:
        """Load the networks and optimiser state of ``checkpoint`` (``--init-from``): not
        its step, random generators or replay, which are this run's own."""
        self._load_networks(checkpoint)
        log.info("networks and optimiser state from %s", checkpoint)

    def _seed_source(self, seed_replay: str) -> Path:
        """The folder ``--seed-replay`` names, or the planner's episodes played for it."""
        episodes = planner_episodes(seed_replay)
        if episodes is None:
            return Path(seed_replay)
        c = self.config
        return planner_transitions(
            self.run.path, c.robot, c.device, self.info.discrete, c.seed, episodes
        )

    def _seed_replay(self, source_dir: Path) -> None:
        if is_transitions_folder(source_dir):
            self._seed_replay_from_rollout(source_dir)
            return
        source = RunDir.open(source_dir)
        if source.config.robot != self.config.robot:
            raise ValueError(
                f"{source_dir} is a {source.config.robot} run, not {self.config.robot}"
            )
        if get_algo(source.config.algo).encoder != self.info.encoder:
            raise ValueError(
                f"{source_dir} ({source.config.algo}) stores other features than "
                f"{self.config.algo}; seed from a run with the same encoder"
            )
        checkpoint = source.checkpoint_path("latest")
        try:
            self.replay.extend_from(checkpoint / "replay")
        except (OSError, ValueError, EOFError, KeyError) as error:
            detail = first_line(error)
            raise ValueError(f"{checkpoint / 'replay'} cannot be read back: {detail}") from error

    def _seed_replay_from_rollout(self, folder: Path) -> None:
        """Start the replay with a rollout's transitions (``robotkit.transitions``), each
        episode encoded as the loop encodes its own: normalised, through this run's encoder
        (the previous action fed to the GRU where it takes one)."""
        recorded = read_transitions(folder)
        if recorded.robot != self.config.robot:
            raise ValueError(
                f"{folder} holds {recorded.robot} transitions, not {self.config.robot}"
            )
        if recorded.discrete != self.info.discrete:
            kinds = ("continuous", "discrete")
            raise ValueError(
                f"{folder} holds {kinds[recorded.discrete]} actions; {self.config.algo} takes "
                f"{kinds[self.info.discrete]} ones"
            )
        stepper = self.policy.encoder.numpy_stepper()
        mean, std = self.policy.obs_mean.numpy(), self.policy.obs_std.numpy()
        added = 0
        for path, episode in zip(recorded.files, recorded.episodes(), strict=True):
            self._check_recorded_widths(path, episode)
            observations = (episode.observations - mean) / std
            feature, state = stepper.step(observations[0], stepper.initial_state())
            self.replay.start_episode(feature)
            for t in range(episode.steps):
                action: Any = episode.actions[t]
                if self.info.discrete:
                    action = int(action)
                else:
                    action = np.asarray(action, np.float32).reshape(self.policy.action_dim)
                    state = stepper.observe_action(state, action)
                feature, state = stepper.step(observations[t + 1], state)
                end = t == episode.steps - 1
                terminated = bool(episode.terminated[t])
                self.replay.add(action, float(episode.rewards[t]), terminated, feature, end)
            added += episode.steps
        log.info("seeded the replay with %d transitions from %s", added, folder)

    def _check_recorded_widths(self, path: Path, episode: RecordedEpisode) -> None:
        """ValueError naming ``path`` where its observations or actions are not this robot's."""
        observation_dim = len(self.policy.obs_mean)
        action_width = 1 if self.info.discrete else self.policy.action_dim
        actions = episode.actions.reshape(episode.steps, -1)
        if episode.observations.shape[1:] != (observation_dim,) or actions.shape[1] != action_width:
            raise ValueError(
                f"{path} holds {episode.observations.shape[1:]} observations and "
                f"{actions.shape[1]}-wide actions; {self.config.robot} has {observation_dim} and "
                f"{action_width}"
            )

    def _restore(self, folder: Path) -> None:
        """Continue from the (checked, ``RunDir.intact_checkpoint``) checkpoint in
        ``folder``; ValueError naming the file whose content does not fit this run."""
        agent_state, state = self._load_networks(folder)
        try:
            torch.set_rng_state(agent_state["torch_rng"])
        except (KeyError, TypeError, RuntimeError) as error:
            raise ValueError(f"{folder / 'agent.pt'} does not fit this run: {error}") from error
        try:
            self.rng.bit_generator.state = state["numpy_rng"]
            self.step = int(state["step"])
            self.episode = int(state["episode"])
            self.resumes = int(state.get("resumes", 0)) + 1
            self.last_return = float(state["last_return"])
            self.last_eval = (float(state["last_eval_mean"]), float(state["last_eval_std"]))
            self.elapsed_s = float(state["elapsed_s"])
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{folder / 'state.json'} lacks or garbles {error}") from error
        try:
            self.replay.load(folder / "replay")
        except (OSError, ValueError, EOFError) as error:
            detail = first_line(error)
            raise ValueError(f"{folder / 'replay'} cannot be read back: {detail}") from error
        self.run.truncate_metrics(self.step)

    def _load_networks(self, folder: Path) -> tuple[dict[str, Any], dict[str, Any]]:
        """Load the policy's and the agent's weights and optimiser state from the checkpoint
        in ``folder`` (this run's or, fine-tuning, another's); (the agent file's whole
        content, the trainer state). ValueError naming the file that does not fit."""
        policy_state, agent_state, state = self.run.load_checkpoint(folder)
        try:
            self.policy.load_state_dict(policy_state)
        except RuntimeError as error:
            raise ValueError(f"{folder / 'policy.pt'} does not fit this run: {error}") from error
        try:
            self.agent.load_state_dict(agent_state["agent"])
        except (KeyError, TypeError, RuntimeError) as error:
            raise ValueError(f"{folder / 'agent.pt'} does not fit this run: {error}") from error
        return agent_state, state

    def save_checkpoint(self) -> Path:
        """Write a checkpoint of the current step (atomic; see ``RunDir``)."""
        if self.learner is not None:
            self.learner.drain()  # the agent's state is then that of the owed updates done
        self.elapsed_s = self.run_time()
        state = {
            "step": self.step,
            "episode": self.episode,
            "resumes": self.resumes,
            "numpy_rng": self.rng.bit_generator.state,
            "last_return": self.last_return,
            "last_eval_mean": self.last_eval[0],
            "last_eval_std": self.last_eval[1],
            "elapsed_s": self.elapsed_s,
        }
        agent_state = {"agent": self.agent.state_dict(), "torch_rng": torch.get_rng_state()}
        return self.run.save_checkpoint(
            self.step, self.policy, agent_state, state, self.replay.save
        )

    # -- the loop --------------------------------------------------------------------------

    def run_training(self) -> TrainResult:
        """Train to ``config.steps``; the control loop under real-time scheduling for the
        run when ``config.control_priority`` asks for it (``robotkit.realtime``)."""
        with contextlib.ExitStack() as scheduling:
            with self._discarded_if_it_fails():  # refused before anything was trained
                scheduling.enter_context(realtime(self.config.control_priority))
            return self._run_training()

    def _run_training(self) -> TrainResult:
        c = self.config
        self._evaluations = Evaluations(lambda: make_env(c))
        progress = (
            ()
            if self.progress is None
            else (ProgressReport(self.progress, self.progress_interval_s),)
        )
        self._handlers = (self._evaluations, Checkpoints(), *progress)
        with self._discarded_if_it_fails():  # a device that cannot be opened, a bad callback
            link = DeviceLink(lambda: make_env(c), c.device_patience_s, self.run.faults_path)
            self.link = link
            try:
                for callback in (*self.callbacks, *self._handlers):
                    callback.on_start(self)
            except BaseException:
                link.close()
                self._end_callbacks(self._result())
                raise
        if c.learner_thread():
            assert c.batch_size is not None
            learner_rng = np.random.default_rng(self.rng.integers(2**63))
            self.learner = BackgroundLearner(self.agent, self.replay, c.batch_size, learner_rng)
        try:
            self._loop(link)
            if self.learner is not None:
                self.learner.drain()
            stopped_early = self.stopped_by is not None and self.step < c.steps
            if stopped_early and self.step % c.checkpoint_interval:
                self.save_checkpoint()  # stopped by a callback: the run stays resumable
        except DeviceTimeout as error:
            raise self._stopped(f"the device went silent at step {self.step} ({error})") from error
        except DeviceError as error:  # a refusal (another robot, the login): not waited out
            raise self._stopped(
                f"the device refused the run at step {self.step} ({error})"
            ) from error
        except KeyboardInterrupt as error:
            raise self._stopped(f"interrupted at step {self.step}") from error
        finally:
            if self.learner is not None:
                self.learner.close()
                self.learner = None
            link.close()
            self._end_callbacks(self._result())  # also after a stop by a signal or the device
        return self._result()

    def _stopped(self, why: str) -> TrainingStopped:
        """A checkpoint of where the run stopped, and the error that says so."""
        self.save_checkpoint()
        return TrainingStopped(f"{why}; checkpoint saved", self.run.path, self.step)

    def _result(self) -> TrainResult:
        return TrainResult(
            run_dir=self.run.path,
            steps=self.step,
            episodes=self.episode,
            last_eval_mean=self.last_eval[0],
            last_eval_std=self.last_eval[1],
            evaluations=tuple(self.evaluations),
            stopped_by=self.stopped_by,
        )

    def _end_callbacks(self, result: TrainResult) -> None:
        for callback in (*self.callbacks, *self._handlers):
            callback.on_end(self, result)

    def _stop_if(self, answer: bool | None, callback: Callback) -> None:
        """A hook's answer: ``False`` stops the run after this step."""
        if answer is False and self.stopped_by is None:
            self.stopped_by = type(callback).__name__

    def run_time(self, now: float | None = None) -> float:
        """Seconds the run has trained by ``now`` (``perf_counter``; default: now), its
        earlier sessions included."""
        if self._clock is None:
            return self.elapsed_s
        return self._clock[0] + (time.perf_counter() if now is None else now) - self._clock[1]

    def _loop(self, link: DeviceLink) -> None:
        """Steps until ``config.steps``: act, step the device, store the transition, update;
        the handlers (``robotkit.train.handlers``) and callbacks do the rest after each step."""
        c = self.config
        assert c.warmup_steps is not None
        collector = Collector(self, link)
        step_handlers = [h for h in (*self._handlers, *self.callbacks) if overrides_on_step(h)]
        self._clock = (self.elapsed_s, time.perf_counter())
        # the first session's first reset is seeded with ``seed``, a resumed session's with
        # ``seed + step``; later resets continue the env's own generator
        collector.start_episode(seed=c.seed + self.step if self.resumes else c.seed)
        while self.step < c.steps:
            # a fine-tuned run's warm-up is played by its loaded policy, not at random
            action = collector.act(explore=self.step >= c.warmup_steps or c.init_from is not None)
            try:
                observation, reward, terminated, truncated, info = link.env.step(
                    collector.to_env(action)
                )
            except DeviceTimeout as fault:  # the episode so far stays in replay, as it is
                interrupted = collector.tally.length
                reconnected = self._ride_through(link, fault, "episode", interrupted)
                collector.start_episode(first=reconnected)
                if self.stopped_by is not None:
                    break
                continue
            episode_end = bool(terminated or truncated)
            collector.store(action, observation, float(reward), bool(terminated), episode_end)
            self.step += 1
            self._update()
            if episode_end:
                self._end_episode(collector, info)
            for handler in step_handlers:
                self._stop_if(handler.on_step(self), handler)
            if self.stopped_by is not None:
                break
        self.elapsed_s = self.run_time()
        self._clock = None

    def _update(self) -> None:
        """The gradient updates due at this step, if any are (owed to the learner thread):
        ``updates_per_step`` of them every ``update_every`` steps after the warm-up."""
        c = self.config
        assert c.warmup_steps is not None and c.batch_size is not None
        assert c.update_every is not None
        if self.step < max(c.warmup_steps, c.batch_size) or self.step % c.update_every:
            return
        for _ in range(c.updates_per_step):
            if self.learner is not None:
                self.learner.owe(self.step)
            else:
                self.agent.update(self.replay.sample(c.batch_size, self.rng), self.step)

    def _end_episode(self, collector: Collector, info: dict[str, Any]) -> None:
        """Record the finished episode, evaluate on a robot if due, and start the next."""
        tally = collector.tally
        now = time.perf_counter()
        self.episode += 1
        self.last_return = tally.total
        with collector.agent_lock:
            losses = self.agent.pop_losses()
        finished = EpisodeEnd(
            step=self.step,
            episode=self.episode,
            episode_return=tally.total,
            length=tally.length,
            steps_per_s=tally.length / max(now - tally.started_s, 1e-9),
            safety_trips=int(info.get("episode_safety_trips", 0)),
            mean_abs_delta_action=tally.delta_sum / max(tally.length - 1, 1),
            losses=losses,
            randomized=dict(info.get("randomized", {})),
        )
        self._record_episode(finished, self.run_time(now))
        # a robot has one body: a due evaluation runs here, between two episodes
        collector.start_episode(first=self._evaluations.between_episodes(self))

    def _reset(self, link: DeviceLink, seed: int | None, run_time_s: float) -> np.ndarray:
        """The first observation of an episode on ``link``'s device (reopened if silent)."""
        try:
            observation, _ = link.env.reset(seed=seed)
        except DeviceTimeout as fault:
            return self._ride_through(link, fault, "reset")
        return np.asarray(observation)

    def _evaluate_on_robot(self, link: DeviceLink, run_time_s: float) -> EvaluationOnRobot:
        """Evaluate on the robot between episodes. An evaluation the device's silence cut
        short is not recorded (and said); the first observation of the reconnected device."""
        try:
            self._evaluate(link.env, run_time_s)
        except DeviceTimeout as fault:
            log.warning(
                "the evaluation at step %d was cut short; it runs again after the next episode",
                self.step,
            )
            return EvaluationOnRobot(False, self._ride_through(link, fault, "evaluation"))
        return EvaluationOnRobot(True, None)

    def _ride_through(
        self, link: DeviceLink, fault: DeviceTimeout, during: str, interrupted_steps: int = 0
    ) -> np.ndarray:
        """Wait for the silent device (:meth:`DeviceLink.ride_through`), write the fault's
        metrics row and tell the callbacks: the reconnected device's first observation."""
        first, _ = link.ride_through(fault, self.step, self.run_time())
        record = DeviceFault(
            step=self.step,
            during=during,
            interrupted_steps=interrupted_steps,
            downtime_s=link.last_downtime_s,
            tries=link.last_tries,
            faults=link.faults,
            total_downtime_s=link.downtime_s,
        )
        self.run.append_metrics(
            {
                "steps": self.step,
                "device_faults": record.faults,
                "downtime_s": record.downtime_s,
                "interrupted_steps": record.interrupted_steps,
                "time_s": self.run_time(),
            }
        )
        for callback in self.callbacks:
            self._stop_if(callback.on_fault(self, record), callback)
        return np.asarray(first)

    def _env_action_map(self) -> Callable[[Any], Any]:
        """Policy units ([-1, 1], stored in replay) to the env's: the identity for every
        robot, the action box's scale and offset for a Gymnasium task whose box differs."""
        if self.info.discrete:
            return lambda action: action
        low, high = self.robot.action_bounds()
        if np.all(low == -1.0) and np.all(high == 1.0):
            return lambda action: action
        scale, offset = (high - low) / 2, (high + low) / 2
        return lambda action: (action * scale + offset).astype(np.float32)

    def _record_episode(self, episode: EpisodeEnd, time_s: float) -> None:
        self.run.append_metrics(
            {
                "steps": episode.step,
                "episode": episode.episode,
                "episode_return": episode.episode_return,
                "episode_length": episode.length,
                **episode.losses,
                "steps_per_s": episode.steps_per_s,
                "safety_trips": episode.safety_trips,
                "mean_abs_delta_action": episode.mean_abs_delta_action,
                "time_s": time_s,
            }
        )
        if episode.randomized:
            self.run.append_draws(episode.step, episode.episode, episode.randomized)
        for callback in self.callbacks:
            self._stop_if(callback.on_episode(self, episode), callback)

    def _evaluate(self, env: gym.Env[Any, Any], time_s: float) -> None:
        c = self.config
        first_seed = c.seed + EVAL_SEED_OFFSET
        lock = self.learner.agent_lock if self.learner is not None else contextlib.nullcontext()
        mean, std, returns = evaluate(self.policy, env, c.eval_episodes, first_seed)
        self.last_eval = (mean, std)
        self.evaluations.append((self.step, mean, std))
        self.run.append_metrics(
            {"steps": self.step, "eval_mean": mean, "eval_std": std, "time_s": time_s}
        )
        best = self.run.best_eval()
        is_best = best is None or mean > best[1]
        if is_best:
            with lock:  # the learner thread must not change the weights mid-save
                self.run.save_best_policy(self.step, self.policy, mean, std)
        evaluation = Evaluation(self.step, mean, std, tuple(returns), first_seed, is_best)
        with lock:  # the weights hold still while a callback looks at them
            for callback in self.callbacks:
                self._stop_if(callback.on_evaluation(self, evaluation), callback)


def train(
    config: TrainConfig | RunPlan,
    run_dir: Path | None = None,
    resume: bool = False,
    progress: Callable[[Progress], None] | None = None,
    callbacks: Sequence[Callback] = (),
) -> TrainResult:
    """Train ``config`` into ``run_dir`` (or continue it with ``resume``), or the run a
    ``RunPlan`` planned; see ``Trainer`` and, for ``callbacks``, ``robotkit.train.callbacks``."""
    trainer = Trainer(config, run_dir, resume=resume, progress=progress, callbacks=callbacks)
    return trainer.run_training()


__all__ = [
    "EVAL_SEED_OFFSET",
    "Progress",
    "TrainResult",
    "Trainer",
    "TrainingStopped",
    "evaluate",
    "make_agent",
    "make_env",
    "plan_run",
    "prepare_config",
    "record_episode",
    "run_episode",
    "train",
]  # the episode helpers live in robotkit.train.episodes; they stay importable from here
