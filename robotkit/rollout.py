"""Run a policy on a robot for a few episodes (``robotkit rollout``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from robotkit.envs import make_env
from robotkit.robots.pendulum import pendulum_angle
from robotkit.targets import is_twin
from robotkit.transitions import TransitionRecorder
from robotkit.video import write_video

PolicyFn = Callable[[np.ndarray, bool], Any]
"""(observation, episode_start) -> action."""


CONTROLLERS = ("random", "zero", "swing-up", "mpc")
"""The policies named by a word rather than a file."""

UPRIGHT_ANGLE_RAD = 0.3
"""|θ| within which the pendulum counts as upright (``EpisodeResult.upright_from``)."""


@dataclass(frozen=True)
class RolloutPolicy:
    """Which policy to roll out: ``random``, ``zero``, ``swing-up`` (the pendulum's
    model-based reference controller, ``robotkit.control.swingup``), ``mpc`` (the sampling
    planner, ``robotkit.control.mpc``) or an exported ONNX file.

    ``model`` and ``clairvoyant`` are the planner's: the twin URL it plans on (default: the
    device's twin, or the default twin for a board), and whether it reads the twin's exact
    state and future latencies instead of the observation."""

    kind: str
    path: Path | None = None
    model: str | None = None
    clairvoyant: bool = False
    planner_design: Any = None
    """The planner's :class:`~robotkit.control.mpc.MpcDesign` (None: its defaults), for
    benches that search for a tighter bound (``bench/planner_bound.py``)."""

    @classmethod
    def parse(cls, text: str, model: str | None = None, clairvoyant: bool = False) -> RolloutPolicy:
        if (model is not None or clairvoyant) and text != "mpc":
            raise ValueError("--model and --clairvoyant are the planner's: use --policy mpc")
        if model is not None and clairvoyant:
            raise ValueError("--clairvoyant plans on the device's own twin: drop --model")
        if model is not None and not is_twin_url(model):
            raise ValueError(
                f"--model must be a twin (twin, twin://PRESET or twin://FILE.toml), got {model!r}"
            )
        if text in CONTROLLERS:
            return cls(text, model=model, clairvoyant=clairvoyant)
        path = Path(text)
        if (path / "config.json").is_file() and (path / "checkpoints").is_dir():
            raise ValueError(
                f"{text} is a training run; export its policy first: robotkit export {text} "
                "--checkpoint best -o policy.onnx"
            )
        if not path.is_file():
            raise FileNotFoundError(
                f"policy must be 'random', 'zero', 'swing-up', 'mpc' or an ONNX file; {text!r}"
            )
        return cls("onnx", path)

    def discrete_mode(self, requested: bool) -> bool:
        """The action mode to roll out in: an exported policy decides it itself."""
        if self.kind == "swing-up":
            if requested:
                raise ValueError(
                    "the swing-up controller acts in continuous actions; drop --discrete"
                )
            return False
        if self.kind != "onnx":
            return requested
        from robotkit.runtime import read_info

        assert self.path is not None
        discrete = read_info(self.path).discrete
        if requested and not discrete:
            raise ValueError(f"{self.path} is a continuous policy; drop --discrete")
        return discrete

    def build(self, env: gym.Env[Any, Any], robot: str, device: str = "twin") -> PolicyFn:
        space = env.action_space
        if self.kind == "random":
            return lambda observation, start: space.sample()
        if self.kind == "zero":
            zero = (
                len(env.unwrapped.robot.discrete_actions) // 2  # type: ignore[attr-defined]
                if isinstance(space, gym.spaces.Discrete)
                else np.zeros(space.shape or (), dtype=np.float32)
            )
            return lambda observation, start: zero
        if self.kind == "swing-up":
            return _swing_up_policy(robot)
        if self.kind == "mpc":
            return self._mpc_policy(env, robot, device)
        from robotkit.runtime import OnnxPolicy

        assert self.path is not None
        policy = OnnxPolicy(self.path, robot=robot)

        def act(observation: np.ndarray, start: bool) -> Any:
            if start:
                policy.reset()
            return policy.act(observation)

        return act

    def _mpc_policy(self, env: gym.Env[Any, Any], robot: str, device: str) -> ControllerPolicy:
        if robot != "pendulum":
            raise ValueError(f"the MPC plans for the pendulum's twin; {robot} has none")
        from robotkit.control.mpc import MpcController, TwinModel

        twin = env.unwrapped.device  # type: ignore[attr-defined]
        is_twin = hasattr(twin, "plant") and hasattr(twin, "mcu")
        if self.clairvoyant and not is_twin:
            raise ValueError("--clairvoyant reads the twin's own state: it needs a twin --device")
        discrete = isinstance(env.action_space, gym.spaces.Discrete)
        if self.model is None and is_twin:
            model = TwinModel.from_twin(twin)
        else:
            model = planning_twin(self.model or "twin")
        controller = MpcController(
            model,
            self.planner_design,
            discrete=discrete,
            clairvoyant_twin=twin if self.clairvoyant else None,
        )
        return ControllerPolicy(controller)


def is_twin_url(url: str) -> bool:
    """``twin``, ``twin://PRESET`` or ``twin://FILE.toml`` (with or without a query)."""
    return is_twin(url)


def planning_twin(url: str) -> Any:
    """The model the planner plans on: that of a twin built from ``url`` (then closed)."""
    from robotkit.control.mpc import TwinModel
    from robotkit.devices import make_device
    from robotkit.robots.pendulum import PENDULUM

    twin = make_device(PENDULUM, url)
    try:
        return TwinModel.from_twin(twin)
    finally:
        twin.close()


class ControllerPolicy:
    """A controller with ``reset()`` and ``act(observation)`` as a :data:`PolicyFn`; a
    planner's wall-clock time per planning call is kept for :class:`EpisodeResult`."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller

    def __call__(self, observation: np.ndarray, start: bool) -> Any:
        if start:
            self.controller.reset()
        return self.controller.act(observation)

    def take_planning_times(self) -> tuple[float, ...]:
        times = getattr(self.controller, "times", None)
        return tuple(times.take()) if times is not None else ()


def _swing_up_policy(robot: str) -> PolicyFn:
    if robot != "pendulum":
        raise ValueError(f"the swing-up controller is the pendulum's; {robot} has none")
    from robotkit.control.swingup import SwingUpController

    controller = SwingUpController()

    def act(observation: np.ndarray, start: bool) -> Any:
        if start:
            controller.reset()
        return controller.act(observation)

    return act


@dataclass(frozen=True)
class EpisodeResult:
    episode: int
    episode_return: float
    steps: int
    safety_trips: int
    video: Path | None
    upright_from: int | None = None
    """The pendulum: the step from which it stayed upright (|θ| < 0.3 rad) to the end;
    None if it was not upright at the end (or for another robot)."""
    planning_s: tuple[float, ...] = ()
    """A planner's wall-clock seconds per planning call, this episode's (else empty)."""
    distance_m: float | None = None
    """The quadruped: the distance walked (``info["episode_distance_m"]``); None for another
    robot."""


def run_rollout(
    robot: str,
    policy: RolloutPolicy,
    episodes: int,
    seed: int = 0,
    discrete: bool = False,
    device: str = "twin",
    video: str | Path | None = None,
    max_steps: int | None = None,
    view: bool = False,
    recorder: TransitionRecorder | None = None,
) -> Iterator[EpisodeResult]:
    """Roll ``policy`` out for ``episodes`` episodes; yields one result per episode.

    ``max_steps`` ends each episode early (rendering a whole episode takes a while);
    ``view`` shows them in MuJoCo's viewer, in real time (``render_mode="human"``);
    ``recorder`` writes each episode's transitions (``robotkit.transitions``)."""
    render_mode = "human" if view else "rgb_array" if video else None
    discrete = policy.discrete_mode(discrete)
    env = make_env(robot, discrete, device, render_mode)
    try:
        env.action_space.seed(seed)
        act = policy.build(env, robot, device)
        for episode in range(episodes):
            frames: list[np.ndarray] = []
            observation, info = env.reset(seed=seed if episode == 0 else None)
            total, steps, start, done = 0.0, 0, True, False
            upright_from: int | None = None
            if recorder is not None:
                recorder.start(observation)
            while not done:
                action = act(observation, start)
                observation, reward, terminated, truncated, info = env.step(action)
                if recorder is not None:
                    recorder.add(action, float(reward), bool(terminated), observation)
                start, done = False, terminated or truncated
                done = done or (max_steps is not None and steps + 1 >= max_steps)
                total += float(reward)
                steps += 1
                if robot == "pendulum":
                    upright = abs(pendulum_angle(observation)) < UPRIGHT_ANGLE_RAD
                    upright_from = (upright_from or steps) if upright else None
                if video and episode == 0:
                    frames.append(env.render())  # type: ignore[arg-type]
            if recorder is not None:
                recorder.end_episode()
            written = None
            if video is not None and frames:
                written = write_video(video, frames, env.metadata["render_fps"])
            times = act.take_planning_times() if isinstance(act, ControllerPolicy) else ()
            trips = info.get("episode_safety_trips", 0)
            distance = info.get("episode_distance_m")
            yield EpisodeResult(
                episode,
                total,
                steps,
                trips,
                written,
                upright_from,
                times,
                None if distance is None else float(distance),
            )
    finally:
        env.close()


@dataclass(frozen=True)
class PlanningTime:
    """A planner's time per planning call over some episodes, against the control period."""

    calls: int
    mean_s: float
    p95_s: float
    period_s: float

    @classmethod
    def of(cls, results: list[EpisodeResult], period_s: float) -> PlanningTime | None:
        """None when no episode planned (a policy that does not plan)."""
        times = [t for result in results for t in result.planning_s]
        if not times:
            return None
        return cls(len(times), float(np.mean(times)), float(np.percentile(times, 95)), period_s)

    @property
    def fits(self) -> bool:
        """Whether 95 % of the planning calls end inside the control period."""
        return self.p95_s < self.period_s

    def describe(self) -> str:
        verdict = "fits" if self.fits else "does not fit"
        return (
            f"planning time per control step ({self.calls} planned steps): mean "
            f"{self.mean_s * 1e3:.1f} ms, p95 {self.p95_s * 1e3:.1f} ms: {verdict} the "
            f"{self.period_s * 1e3:g} ms control period"
        )


def score_policy(path: Path, seed: int, device: str = "twin", episodes: int = 10) -> list[float]:
    """Episode returns of the exported policy at ``path`` on its own robot, the first reset
    seeded with ``seed``: an evaluation, as the trainer runs one, in onnxruntime."""
    return [result.episode_return for result in score_episodes(path, seed, device, episodes)]


def score_episodes(
    path: Path, seed: int, device: str = "twin", episodes: int = 10
) -> list[EpisodeResult]:
    """:func:`score_policy`'s episodes whole (the quadruped's distances among them)."""
    from robotkit.runtime import read_info

    robot = read_info(path).robot
    return list(run_rollout(robot, RolloutPolicy("onnx", path), episodes, seed, device=device))
