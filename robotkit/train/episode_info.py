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
        self._last: dict[str, Any] | None = None

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._last = dict(info)
        return observation, reward, terminated, truncated, info

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        if self._last is not None:
            self.finals.append(self._last)
        self._last = None
        return self.env.reset(**kwargs)

    def episode_figures(self) -> list[dict[str, float]]:
        """Per finished episode, the :data:`EPISODE_FIGURES` its last ``info`` holds."""
        finals = [*self.finals, *([self._last] if self._last is not None else [])]
        return [
            {key: float(info[key]) for key in EPISODE_FIGURES if key in info} for info in finals
        ]
