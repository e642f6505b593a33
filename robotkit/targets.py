"""What a run acts on, parsed once: a device URL and a task name, as typed values.

A device is a string at the edge (``--device``, ``gymnasium.make(..., device=...)``,
``config.json``); :func:`parse_device` reads it into a :class:`TwinURL` (the in-process
twin: a realism preset or file, and a query of realism fields) or a :class:`BoardURL` (a
board over MQTT or serial). A task is a robot's name or a Gymnasium env as ``gym:<env id>``;
:func:`parse_task` reads it into a :class:`Task`. The layers below take these values and
never look at the strings' prefixes again. This module imports nothing of robotkit, so every
layer may use it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

TWIN = "twin"
"""The default device: the robot's twin with its default realism."""
BOARD_SCHEMES = ("mqtt", "mqtts", "serial")
"""URL schemes of a real board (or a twin served as one, ``robotkit sim-device``)."""
REALISM_FILE_SUFFIX = ".toml"
"""A twin name ending so is a realism file (``twin://my-robot.toml``)."""
GYM_PREFIX = "gym:"
"""A task named so is a Gymnasium env: ``gym:Hopper-v5``."""


@dataclass(frozen=True)
class TwinURL:
    """``twin``, ``twin://PRESET``, ``twin://FILE.toml`` (``twin:///abs/FILE.toml``), each
    with an optional query of realism fields (``?calibration_seed=7&encoder_counts=4096``)."""

    url: str
    """The URL as given."""
    name: str = ""
    """What follows ``twin://`` before the query: a preset, a realism file, or ``""`` (the
    default realism)."""
    query: str = ""
    """The query without its ``?``; ``""`` for none."""

    is_twin: ClassVar[bool] = True

    @property
    def realism_file(self) -> str | None:
        """The realism file the URL names, or None for a preset."""
        return self.name if self.name.endswith(REALISM_FILE_SUFFIX) else None

    @property
    def randomized(self) -> bool:
        """Whether it is ``twin://randomized`` (per-episode draws around the default)."""
        return self.name == "randomized"

    @property
    def base(self) -> str:
        """The URL without its query."""
        return f"{TWIN}://{self.name}" if self.name else TWIN


@dataclass(frozen=True)
class BoardURL:
    """``mqtt[s]://[user:password@]host[:port]/robot-id[?...]`` or
    ``serial:///dev/ttyACM0[?...]``: a board (or a served twin) behind a transport, whose
    own factory reads the rest of the URL."""

    url: str
    """The URL as given."""
    scheme: str
    """One of :data:`BOARD_SCHEMES`."""

    is_twin: ClassVar[bool] = False


DeviceURL = TwinURL | BoardURL


def parse_device(url: str) -> DeviceURL:
    """The device named by ``url``; ValueError naming the forms for anything else."""
    base, _, query = url.partition("?")
    scheme, separator, rest = base.partition("://")
    if scheme == TWIN and (separator or base == TWIN):
        return TwinURL(url, rest, query)
    if separator and scheme in BOARD_SCHEMES:
        return BoardURL(url, scheme)
    raise ValueError(
        f"unknown device {url!r}: use 'twin', 'mqtt://host:port/robot-id' or "
        "'serial:///dev/ttyACM0'"
    )


def is_twin(url: str) -> bool:
    """Whether ``url`` names the in-process twin (False for a board or an unknown device)."""
    try:
        return parse_device(url).is_twin
    except ValueError:
        return False


@dataclass(frozen=True)
class Task:
    """A robot of the kit (``pendulum``) or a Gymnasium env (``gym:Hopper-v5``)."""

    name: str
    """The name as given, the one ``config.json`` records."""
    gym_id: str | None = None
    """The Gymnasium env id of a ``gym:`` task, None for a robot."""

    @property
    def is_gym(self) -> bool:
        return self.gym_id is not None


def parse_task(name: str) -> Task:
    """The task named ``name`` (its syntax only: ``robotkit.robots.get_robot`` checks that
    the robot or the env exists)."""
    if name.startswith(GYM_PREFIX):
        return Task(name, name.removeprefix(GYM_PREFIX))
    return Task(name)


__all__ = [
    "BOARD_SCHEMES",
    "GYM_PREFIX",
    "TWIN",
    "BoardURL",
    "DeviceURL",
    "Task",
    "TwinURL",
    "is_twin",
    "parse_device",
    "parse_task",
]
