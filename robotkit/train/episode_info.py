"""What an episode's last ``info`` said, kept for the figures an evaluation prints beside the
return (the quadruped's distance walked, ``info["episode_distance_m"]``)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

EPISODE_FIGURES = {"episode_distance_m": ("distance", "m")}
"""``info`` keys an evaluation reports per episode: key -> (name, unit)."""


class LastInfo(gym.Wrapper[Any, Any, Any, Any]):
    """Records each finished episode's last ``info`` in :attr:`finals`."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        self.finals: list[dict[str, Any]] = []
        self.final_observations: list[Any] = []
        """Each finished episode's last observation, beside :attr:`finals`."""
        self._last: dict[str, Any] | None = None
        self._last_observation: Any = None

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._last = dict(info)
        self._last_observation = observation
        return observation, reward, terminated, truncated, info

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._close_episode()
        return self.env.reset(**kwargs)

    def _close_episode(self) -> None:
        if self._last is not None:
            self.finals.append(self._last)
            self.final_observations.append(self._last_observation)
        self._last = None

    def episodes(self) -> list[tuple[Any, dict[str, Any]]]:
        """(last observation, last info) of every episode so far, the running one last."""
        self._close_episode()
        return list(zip(self.final_observations, self.finals, strict=True))

    def episode_figures(self) -> list[dict[str, float]]:
        """Per finished episode, the :data:`EPISODE_FIGURES` its last ``info`` holds."""
        finals = [*self.finals, *([self._last] if self._last is not None else [])]
        return [
            {key: float(info[key]) for key in EPISODE_FIGURES if key in info} for info in finals
        ]
