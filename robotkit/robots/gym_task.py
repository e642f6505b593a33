"""Any Gymnasium env as a task robotkit trains on: ``robotkit train gym:Hopper-v5``.

The spec is read off the env itself: its observation box (one field per entry, the box's
bounds, often infinite), its actions (a box, scaled to the policy's [-1, 1] by its bounds, or
a discrete set), its episode length and reward threshold from the registry. There is no
device, no MCU and no safety loop: those parts of a run are simply absent (zero safety
trips). This is what lets the paper's Table I tasks be run with the kit's trainer.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from robotkit.robots.base import DiscreteAction, ObservationField, RewardBreakdown, RobotSpec
from robotkit.targets import parse_task

DEFAULT_EPISODE_STEPS = 1_000
"""Episode length of an env whose registration gives none."""


def is_gym_task(name: str) -> bool:
    return parse_task(name).is_gym


@dataclass(frozen=True)
class GymTaskSpec(RobotSpec):
    """A Gymnasium env's spaces, as a robot spec."""

    env_id: str = ""
    action_low: tuple[float, ...] = ()
    action_high: tuple[float, ...] = ()

    @property
    def discrete(self) -> bool:
        return bool(self.discrete_actions)

    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.discrete:
            return super().action_bounds()
        return (
            np.array(self.action_low, dtype=np.float32),
            np.array(self.action_high, dtype=np.float32),
        )

    def reward(self, observation: np.ndarray, previous: np.ndarray | None) -> RewardBreakdown:
        raise TypeError(f"{self.env_id} computes its own reward (env.step returns it)")


def _observation_fields(space: gym.spaces.Box) -> tuple[ObservationField, ...]:
    low, high = space.low.astype(float), space.high.astype(float)
    return tuple(
        ObservationField(f"obs_{i}", "", float(low[i]), float(high[i]), f"entry {i} of the env's")
        for i in range(space.shape[0])
    )


@functools.cache
def gym_task(name: str) -> GymTaskSpec:
    """The spec of ``gym:<env id>``; ValueError for an id Gymnasium does not know, or an env
    whose spaces robotkit's policies cannot act in (a 1-D box of observations, and a 1-D box
    or a discrete set of actions)."""
    env_id = parse_task(name).gym_id or name
    try:
        registration = gym.spec(env_id)
        env = gym.make(env_id)
    except (gym.error.Error, ImportError) as error:
        raise ValueError(f"cannot make Gymnasium env {env_id!r}: {error}") from error
    try:
        observations, actions = env.observation_space, env.action_space
        dt = float(getattr(env.unwrapped, "dt", 0.0))
    finally:
        env.close()
    if not isinstance(observations, gym.spaces.Box) or len(observations.shape) != 1:
        raise ValueError(f"{env_id}: robotkit trains on a 1-D box of observations")
    discrete: tuple[DiscreteAction, ...] = ()
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()
    if isinstance(actions, gym.spaces.Discrete):
        discrete = tuple(DiscreteAction(f"action {i}", float(i)) for i in range(int(actions.n)))
        action_names: tuple[str, ...] = ("action",)
    elif isinstance(actions, gym.spaces.Box) and len(actions.shape) == 1:
        if not (np.all(np.isfinite(actions.low)) and np.all(np.isfinite(actions.high))):
            raise ValueError(f"{env_id}: its action box is unbounded; robotkit scales to bounds")
        low, high = tuple(map(float, actions.low)), tuple(map(float, actions.high))
        action_names = tuple(f"action_{i}" for i in range(actions.shape[0]))
    else:
        raise ValueError(f"{env_id}: robotkit acts in a 1-D box or a discrete set of actions")
    return GymTaskSpec(
        name=name,
        observation_fields=_observation_fields(observations),
        action_names=action_names,
        discrete_actions=discrete,
        control_period_s=dt,
        max_episode_steps=registration.max_episode_steps or DEFAULT_EPISODE_STEPS,
        solved_return=registration.reward_threshold,
        env_id=env_id,
        action_low=low,
        action_high=high,
    )
