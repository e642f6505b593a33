"""Gymnasium envs; importing robotkit registers them."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from robotkit.targets import TWIN, parse_task

ENV_IDS: dict[str, tuple[str, str]] = {
    # id -> (robot, entry point)
    "robotkit/Pendulum-v0": ("pendulum", "robotkit.envs.pendulum:PendulumEnv"),
    "robotkit/PendulumDiscrete-v0": ("pendulum", "robotkit.envs.pendulum:PendulumDiscreteEnv"),
    "robotkit/Quadruped-v0": ("quadruped", "robotkit.envs.quadruped:QuadrupedEnv"),
}


def env_id_for(robot: str, discrete: bool = False) -> str:
    """The env id of ``robot`` in continuous or discrete mode (a Gymnasium task's own id, in
    the mode its actions have); a clear error if none."""
    if parse_task(robot).is_gym:
        from robotkit.robots.gym_task import gym_task

        task = gym_task(robot)
        if task.discrete != discrete:
            has = "discrete" if task.discrete else "continuous"
            raise ValueError(f"{task.env_id} has {has} actions; pick an algorithm for them")
        return task.env_id
    for env_id, (name, _) in ENV_IDS.items():
        if name == robot and ("Discrete" in env_id) == discrete:
            return env_id
    mode = "discrete" if discrete else "continuous"
    raise ValueError(f"robot {robot!r} has no {mode} env (ids: {', '.join(ENV_IDS)})")


class Float32Observations(gym.ObservationWrapper[np.ndarray, Any, np.ndarray]):
    """A Gymnasium task's observations in float32, as robotkit's policies take them."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        space = env.observation_space
        assert isinstance(space, gym.spaces.Box)
        low, high = space.low.astype(np.float32), space.high.astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.asarray(observation, dtype=np.float32)


def make_env(
    robot: str,
    discrete: bool = False,
    device: str = "twin",
    render_mode: str | None = None,
    **options: Any,
) -> gym.Env[Any, Any]:
    """The env of ``robot`` on ``device`` (its twin by default), or a Gymnasium task's env
    (``gym:<env id>``, which has no device)."""
    env_id = env_id_for(robot, discrete)
    if parse_task(robot).is_gym:
        if device != TWIN or options:
            raise ValueError(f"{robot} is a Gymnasium task: it has no device or twin options")
        env = gym.make(env_id, render_mode=render_mode)
        if env.observation_space.dtype != np.float32:  # MuJoCo's tasks observe float64
            env = Float32Observations(env)
        return env
    return gym.make(env_id, device=device, render_mode=render_mode, **options)


def register_envs() -> None:
    """Register every robotkit env id with Gymnasium (idempotent).

    The episode length comes from the robot spec (``gymnasium.spec(id).max_episode_steps``
    says it, as for Gymnasium's own envs); the env also truncates there itself, so it ends
    its episodes when built directly too. Registration imports the specs only, not the envs.
    Gymnasium 1.x has no plugin entry point: ``gymnasium.make("robotkit:robotkit/Pendulum-v0")``
    imports robotkit first, or ``import robotkit`` does.
    """
    from robotkit.robots import get_robot

    for env_id, (robot, entry_point) in ENV_IDS.items():
        if env_id not in gym.registry:
            steps = get_robot(robot).max_episode_steps
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=steps)


__all__ = ["ENV_IDS", "env_id_for", "make_env", "register_envs"]
