"""Episodes of a trained policy: the env of a run's config, one deterministic episode, an
evaluation of several, a recorded one. The loop, the callbacks and ``robotkit eval`` share
them; they know nothing of the loop."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from robotkit.agents.policy import TorchPolicy
from robotkit.agents.registry import get_algo
from robotkit.envs import make_env as make_robot_env
from robotkit.train.config import TrainConfig

EVAL_SEED_OFFSET = 100
"""The eval env is seeded with ``seed + 100`` at every evaluation (as Fujimoto's TD3)."""


def make_env(config: TrainConfig, render_mode: str | None = None) -> gym.Env[Any, Any]:
    """The env of ``config``: the robot's discrete env for discrete algorithms, a
    Gymnasium task's own env for ``gym:<env id>``."""
    discrete = get_algo(config.algo).discrete
    return make_robot_env(config.robot, discrete, config.device, render_mode)


def run_episode(
    policy: TorchPolicy,
    env: gym.Env[Any, Any],
    seed: int | None,
    frames: list[np.ndarray] | None = None,
    max_steps: int | None = None,
) -> float:
    """The return of one episode of the deterministic policy (no exploration), its reset
    seeded with ``seed``; each step's ``env.render()`` goes into ``frames`` if given."""
    obs, _ = env.reset(seed=seed)
    state = policy.initial_state(1)
    total, done, steps = 0.0, False, 0
    while not done:
        with torch.inference_mode():
            out, *state_list = policy(torch.from_numpy(obs).unsqueeze(0), *state)
        state = tuple(state_list)
        action: Any = int(out.argmax()) if policy.discrete else out[0].numpy()
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        steps += 1
        if frames is not None:
            frames.append(env.render())  # type: ignore[arg-type]
        done = terminated or truncated or (max_steps is not None and steps >= max_steps)
    return total


def evaluate(
    policy: TorchPolicy,
    env: gym.Env[Any, Any],
    episodes: int,
    seed: int | None,
    first_frames: list[np.ndarray] | None = None,
) -> tuple[float, float, list[float]]:
    """Mean and std of ``episodes`` returns of the deterministic policy (no exploration);
    the first reset is seeded with ``seed``, the others continue the env's generator. The
    first episode's rendered frames go into ``first_frames`` if given."""
    returns = [run_episode(policy, env, seed, first_frames)]
    returns += [run_episode(policy, env, None) for _ in range(episodes - 1)]
    return float(np.mean(returns)), float(np.std(returns)), returns


def record_episode(
    policy: TorchPolicy, env: gym.Env[Any, Any], seed: int | None, max_steps: int | None = None
) -> list[np.ndarray]:
    """The rendered frames of one deterministic episode on ``env`` (made with
    ``render_mode="rgb_array"``), its reset seeded with ``seed``."""
    frames: list[np.ndarray] = []
    run_episode(policy, env, seed, frames, max_steps)
    return frames


__all__ = ["EVAL_SEED_OFFSET", "evaluate", "make_env", "record_episode", "run_episode"]
