"""What every robot spec provides: the single source that envs, devices and firmware read."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObservationField:
    """One entry of an observation vector."""

    name: str
    """Identifier used in docs, metadata and exported policies."""
    unit: str
    """Physical unit of the value as the device reports it."""
    low: float
    """Smallest value the device can report."""
    high: float
    """Largest value the device can report."""
    description: str
    """What the value is and how the MCU obtains it."""
    typical: float | None = None
    """Half-width of the values met in operation, about the bounds' centre (normalisation
    ``typical``); None: the bounds' half-width. A velocity whose bound is a sensor's range
    but which the safety loop caps far below it gets its operating range here."""


@dataclass(frozen=True)
class DiscreteAction:
    """One entry of a robot's discrete action table (executed on the MCU)."""

    name: str
    """Human-readable name, e.g. ``left fast``."""
    command_delta: float
    """Change of the normalised servo command per control step, in [-1, 1] units."""


@dataclass(frozen=True)
class RewardBreakdown:
    """A reward and its named terms (the terms sum to ``total``)."""

    total: float
    terms: Mapping[str, float]


@dataclass(frozen=True)
class RobotSpec:
    """Spaces, limits, timing and task of one robot.

    A robot module (``robotkit.robots.pendulum``) builds one instance of a subclass and
    overrides :meth:`reward`.
    """

    name: str
    """Short name used on the command line (``pendulum``)."""
    observation_fields: tuple[ObservationField, ...]
    """Observation layout, in order."""
    action_names: tuple[str, ...]
    """One name per continuous action dimension; every action lies in [-1, 1]."""
    discrete_actions: tuple[DiscreteAction, ...]
    """Discrete action table; empty when the robot has no discrete mode."""
    control_period_s: float
    """Time between two actions (and two observations) at the host."""
    max_episode_steps: int
    """Episode length before truncation."""
    solved_return: float | None
    """Episode return at which the task counts as solved, if the task defines one."""

    @property
    def observation_dim(self) -> int:
        return len(self.observation_fields)

    @property
    def discrete_steps(self) -> tuple[float, ...]:
        """Each discrete action's command change, in table order (empty: no discrete mode)."""
        return tuple(action.command_delta for action in self.discrete_actions)

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def observation_low(self) -> np.ndarray:
        return np.array([f.low for f in self.observation_fields], dtype=np.float32)

    @property
    def observation_high(self) -> np.ndarray:
        return np.array([f.high for f in self.observation_fields], dtype=np.float32)

    @property
    def observation_typical(self) -> np.ndarray:
        """Each field's operating half-width (``typical``, else the bounds' half-width)."""
        half_width = (self.observation_high - self.observation_low) / 2
        typical = [f.typical for f in self.observation_fields]
        return np.array(
            [
                half if given is None else given
                for given, half in zip(typical, half_width, strict=True)
            ],
            dtype=np.float32,
        )

    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The env's action bounds per dimension: what the policy's [-1, 1] maps onto
        (every robot's are [-1, 1]; a Gymnasium task's are its action box)."""
        ones = np.ones(self.action_dim, dtype=np.float32)
        return -ones, ones

    def field_index(self, name: str) -> int:
        """Position of the observation field called ``name``."""
        for index, field in enumerate(self.observation_fields):
            if field.name == name:
                return index
        known = ", ".join(f.name for f in self.observation_fields)
        raise KeyError(f"{self.name} has no observation field {name!r} (fields: {known})")

    def reward(self, observation: np.ndarray, previous: np.ndarray | None) -> RewardBreakdown:
        """Reward for arriving at ``observation``; ``previous`` is None on the first step."""
        raise NotImplementedError

    def upright(self, observation: np.ndarray) -> bool | None:
        """Whether ``observation`` shows the task's goal pose held (the pendulum up); None
        for a robot whose task has no such pose."""
        return None

    def observation_table(self) -> str:
        """The observation layout as a Markdown table (used in docstrings and docs)."""
        rows = ["| index | name | unit | range | description |", "|---|---|---|---|---|"]
        for index, f in enumerate(self.observation_fields):
            rows.append(
                f"| {index} | `{f.name}` | {f.unit} | [{f.low:g}, {f.high:g}] | {f.description} |"
            )
        return "\n".join(rows)


def format_steps(steps: tuple[float, ...]) -> str:
    """A discrete action table as ``-0.5 -0.1 0 0.1 0.5``, for messages."""
    return " ".join(f"{step:g}" for step in steps)
