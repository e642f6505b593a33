"""Robot specs: one per robot, the single source every other layer reads."""

from __future__ import annotations

import importlib

from robotkit.robots.base import DiscreteAction, ObservationField, RewardBreakdown, RobotSpec
from robotkit.targets import parse_task

# name -> "module:attribute"; imported on first use so one robot's module never slows another.
_SPECS = {
    "pendulum": "robotkit.robots.pendulum:PENDULUM",
    "quadruped": "robotkit.robots.quadruped:QUADRUPED",
}


def robot_names() -> tuple[str, ...]:
    """Names of every robot robotkit knows."""
    return tuple(_SPECS)


def get_robot(name: str) -> RobotSpec:
    """The spec of robot ``name`` (or of a Gymnasium task, ``gym:<env id>``); a clear
    ``ValueError`` for an unknown name."""
    if parse_task(name).is_gym:
        from robotkit.robots.gym_task import gym_task

        return gym_task(name)
    if name not in _SPECS:
        raise ValueError(
            f"unknown robot {name!r}; robotkit knows: {', '.join(_SPECS)} (or gym:<env id>)"
        )
    module_name, attribute = _SPECS[name].split(":")
    spec: RobotSpec = getattr(importlib.import_module(module_name), attribute)
    return spec


__all__ = [
    "DiscreteAction",
    "ObservationField",
    "RewardBreakdown",
    "RobotSpec",
    "get_robot",
    "robot_names",
]
