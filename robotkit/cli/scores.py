"""One policy scored on several devices: a row per device (``eval`` and ``run``).

A policy trained on one twin meets another robot; ``robotkit eval RUN --device twin --device
twin://hardware`` and ``robotkit run POLICY --device ... --device ...`` put the scores side
by side: the mean return ± std of the episodes, how many ended upright (the pendulum) and
the distance walked (the quadruped). ``robotkit report RUNS --device ... --device ...`` does
so for every run and puts an algorithm's seeds in one cell (:func:`transfer_table`).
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


@dataclass(frozen=True)
class TransferRow:
    """One algorithm on one task: each device's scores, a :class:`DeviceScore` per seed."""

    task: str
    label: str
    scores: Mapping[str, Sequence[DeviceScore]]
    seeds: int
    """The row's runs; a device whose cell holds fewer could not score the others."""


def seeds_cell(scores: Sequence[DeviceScore], seeds: int | None = None) -> str:
    """The seeds' scores on one device: the mean ± std over seeds of each seed's mean
    return, and the episodes that ended upright (or the mean distance walked); with
    ``seeds``, how many of them there are where some could not be scored."""
    if not scores:
        return "—"
    means = [statistics.fmean(e.episode_return for e in score.episodes) for score in scores]
    episodes = [episode for score in scores for episode in score.episodes]
    upright = [e.upright for e in episodes if e.upright is not None]
    distances = [e.distance_m for e in episodes if e.distance_m is not None]
    cell = f"{statistics.fmean(means):,.1f} ± {statistics.pstdev(means):,.1f}"
    if upright:
        cell += f" ({sum(upright)}/{len(upright)} upright)"
    if distances:
        cell += f" ({statistics.fmean(distances):.2f} m)"
    if seeds is not None and len(scores) < seeds:
        cell += f" ({len(scores)} of {seeds} seeds)"
    return cell


def transfer_table(rows: Sequence[TransferRow], devices: Sequence[str]) -> list[str]:
    """A Markdown table, a row per algorithm and task, a column per device."""
    header = ["task", "algorithm", "seeds", *(f"on `{device}`" for device in devices)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [seeds_cell(row.scores[device], row.seeds) for device in devices]
        lines.append("| " + " | ".join([row.task, row.label, str(row.seeds), *cells]) + " |")
    return lines
