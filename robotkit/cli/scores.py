"""One policy scored on several devices: a row per device (``eval`` and ``run``).

A policy trained on one twin meets another robot; ``robotkit eval RUN --device twin --device
twin://hardware`` and ``robotkit run POLICY --device ... --device ...`` put the scores side
by side: the mean return ± std of the episodes, how many ended upright (the pendulum) and
the distance walked (the quadruped).
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotkit.robots.base import RobotSpec


@dataclass(frozen=True)
class EpisodeScore:
    """What one episode scored."""

    episode_return: float
    upright: bool | None
    """The task's goal pose held at the episode's end (``RobotSpec.upright``); None for a
    robot without one."""
    distance_m: float | None
    """The distance walked (the quadruped's ``info["episode_distance_m"]``), else None."""


def episode_score(
    spec: RobotSpec, episode_return: float, last_observation: Any, last_info: Mapping[str, Any]
) -> EpisodeScore:
    distance = last_info.get("episode_distance_m")
    return EpisodeScore(
        episode_return=float(episode_return),
        upright=spec.upright(np.asarray(last_observation)),
        distance_m=None if distance is None else float(distance),
    )


@dataclass(frozen=True)
class DeviceScore:
    """A policy's episodes on one device."""

    device: str
    episodes: tuple[EpisodeScore, ...]

    def cells(self) -> list[str]:
        returns = [episode.episode_return for episode in self.episodes]
        mean, spread = statistics.fmean(returns), statistics.pstdev(returns)
        upright = [e.upright for e in self.episodes if e.upright is not None]
        distances = [e.distance_m for e in self.episodes if e.distance_m is not None]
        return [
            f"`{self.device}`",
            f"{mean:,.1f} ± {spread:,.1f}",
            f"{sum(upright)}/{len(upright)}" if upright else "—",
            f"{statistics.fmean(distances):.2f} m" if distances else "—",
        ]


HEADER = ("device", "mean return ± std", "ended upright", "distance per episode")


def device_table(scores: Sequence[DeviceScore]) -> list[str]:
    """The scores as a Markdown table, a row per device."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(score.cells()) + " |" for score in scores]
    return lines
