"""A rollout's transitions on disk, for a replay to start from (``--seed-replay DIR``).

``robotkit rollout ROBOT --policy mpc --save-transitions DIR`` writes what a controller did
(the planner, the swing-up controller, an exported policy) so that a run can start with it
in replay, as the paper seeds its replay with 100k transitions of an earlier set. The
trainer encodes the raw observations with its own encoder (``robotkit.train.loop``), so the
same folder seeds td3, r-td3 or stack-td3 alike.

Layout::

    DIR/
      transitions.json       robot, device, policy, discrete, seed, format version
      episode_0000.npz       observations [T+1, obs], actions [T, act] (or [T] indices),
                             rewards [T], terminated [T]

Each episode file is written whole and renamed into place, so a rollout stopped part way
leaves its finished episodes readable. Numpy only: no torch.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robotkit.atomic import atomic_write, atomic_write_text

META_FILE = "transitions.json"
FORMAT_VERSION = 1


def is_transitions_folder(path: Path) -> bool:
    """Whether ``path`` holds a rollout's transitions (rather than a run)."""
    return (path / META_FILE).is_file()


@dataclass(frozen=True)
class RecordedEpisode:
    """One episode as the controller played it."""

    observations: np.ndarray
    """[T + 1, observation_dim]: the reset's observation, then each step's."""
    actions: np.ndarray
    """[T, action_dim] in the env's units (the robots': [-1, 1]), or [T] action indices."""
    rewards: np.ndarray
    terminated: np.ndarray

    @property
    def steps(self) -> int:
        return len(self.rewards)


class TransitionRecorder:
    """Writes each episode of a rollout into ``folder`` (absent or empty), made when the
    first episode ends: a rollout that fails before then leaves nothing to clear away."""

    def __init__(self, folder: Path, meta: dict[str, Any]) -> None:
        if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
            raise ValueError(f"{folder} exists and is not an empty folder; pick another")
        self.folder = folder
        self.meta = {"format": FORMAT_VERSION, **meta}
        self.episodes = 0
        self._observations: list[np.ndarray] = []
        self._actions: list[Any] = []
        self._rewards: list[float] = []
        self._terminated: list[bool] = []

    def start(self, observation: np.ndarray) -> None:
        self._observations = [np.asarray(observation, np.float32)]
        self._actions, self._rewards, self._terminated = [], [], []

    def add(self, action: Any, reward: float, terminated: bool, observation: np.ndarray) -> None:
        self._actions.append(action)
        self._rewards.append(float(reward))
        self._terminated.append(bool(terminated))
        self._observations.append(np.asarray(observation, np.float32))

    def end_episode(self) -> Path:
        """Write the episode since :meth:`start`; its file."""
        if not self.episodes:
            self.folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.folder / META_FILE, json.dumps(self.meta, indent=1) + "\n")
        path = self.folder / f"episode_{self.episodes:04d}.npz"
        observations, actions = np.stack(self._observations), np.asarray(self._actions)
        rewards = np.asarray(self._rewards, np.float32)
        terminated = np.asarray(self._terminated, bool)
        atomic_write(
            path,
            lambda temporary: np.savez(
                temporary,
                observations=observations,
                actions=actions,
                rewards=rewards,
                terminated=terminated,
            ),
        )
        self.episodes += 1
        return path


@dataclass(frozen=True)
class RecordedRollout:
    """A folder of recorded episodes (:func:`read_transitions`)."""

    folder: Path
    robot: str
    discrete: bool
    meta: dict[str, Any]
    files: tuple[Path, ...]

    def episodes(self) -> Iterator[RecordedEpisode]:
        """Each episode, checked; ValueError naming a file that does not hold one."""
        for path in self.files:
            yield _read_episode(path)


def read_transitions(folder: Path) -> RecordedRollout:
    """The rollout in ``folder``; ValueError if it is not one or holds no episode."""
    try:
        meta = json.loads((folder / META_FILE).read_text())
        robot, discrete = str(meta["robot"]), bool(meta["discrete"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{folder / META_FILE} is not a rollout's record: {error}") from error
    if meta.get("format") != FORMAT_VERSION:
        raise ValueError(
            f"{folder / META_FILE} has format {meta.get('format')!r}; this robotkit reads "
            f"{FORMAT_VERSION}"
        )
    files = tuple(sorted(folder.glob("episode_*.npz")))
    if not files:
        raise ValueError(f"{folder} holds no recorded episode")
    return RecordedRollout(folder, robot, discrete, meta, files)


def _read_episode(path: Path) -> RecordedEpisode:
    try:
        # numpy leaves its own handle open when the zip is damaged: hand it ours
        with path.open("rb") as handle, np.load(handle) as arrays:
            episode = RecordedEpisode(
                observations=np.asarray(arrays["observations"]),
                actions=np.asarray(arrays["actions"]),
                rewards=np.asarray(arrays["rewards"]),
                terminated=np.asarray(arrays["terminated"]),
            )
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path} cannot be read back: {error}") from error
    steps = episode.steps
    if not (len(episode.observations) == steps + 1 and len(episode.actions) == steps > 0):
        raise ValueError(
            f"{path} holds {len(episode.observations)} observations, {len(episode.actions)} "
            f"actions and {steps} rewards; an episode of T steps has T + 1, T and T"
        )
    return episode


__all__ = [
    "RecordedEpisode",
    "RecordedRollout",
    "TransitionRecorder",
    "is_transitions_folder",
    "read_transitions",
]
