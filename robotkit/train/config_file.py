"""Training settings kept in a file: ``robotkit train ROBOT --config FILE``.

A TOML file names :class:`~robotkit.train.config.TrainConfig` fields, with dashes or
underscores (``warmup-steps = 5000`` or ``warmup_steps = 5000``), as RL Zoo users keep their
hyperparameters; a run's own ``config.json`` is read the same way, so a run can be started
again from what it recorded. Options given on the command line win over the file.

    # pendulum-fast.toml
    algo = "td3"
    steps = 50000
    warmup-steps = 5000
    hidden = [64, 64]
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any

from robotkit.atomic import read_json
from robotkit.train.config import TrainConfig

IGNORED_KEYS = frozenset({"format_version"})
"""Keys a run's ``config.json`` carries besides the config's fields."""


def read_config_file(path: Path, robot: str | None = None) -> dict[str, Any]:
    """The TrainConfig fields set in ``path`` (``.toml`` or ``.json``), checked by name and
    type; ValueError naming the file otherwise, or if it sets another robot than ``robot``."""
    data = _read(path)
    fields = {field.name: field for field in dataclasses.fields(TrainConfig)}
    settings: dict[str, Any] = {}
    for key, value in data.items():
        name = key.replace("-", "_")
        if key in IGNORED_KEYS:
            continue
        if name not in fields:
            raise ValueError(
                f"{path}: unknown setting {key!r} (settings are robotkit train's options, "
                "e.g. warmup-steps, or TrainConfig's fields)"
            )
        settings[name] = _checked(path, key, value, _hints()[name])
    owner = settings.pop("robot", robot)
    if robot is not None and owner != robot:
        raise ValueError(f"{path} is a config for the {owner}, not the {robot}")
    return settings


def _read(path: Path) -> dict[str, Any]:
    if path.suffix == ".json":
        return read_json(path)
    if path.suffix != ".toml":
        raise ValueError(f"{path}: a config file is .toml (or a run's config.json)")
    try:
        import tomllib
    except ImportError:  # Python 3.10
        raise ValueError("a TOML config file needs Python 3.11 or later") from None

    try:
        text = path.read_text("utf-8")
    except FileNotFoundError:
        raise ValueError(f"{path} is missing") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f"{path} cannot be read: {error}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path} is not valid TOML: {error}") from None


def _hints() -> dict[str, Any]:
    return typing.get_type_hints(TrainConfig)


def _checked(path: Path, key: str, value: Any, hint: Any) -> Any:
    """``value`` as the field's type (a list for a tuple field, an int for a float one)."""
    allowed = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if value is None and type(None) in allowed:
        return None
    for kind in allowed:
        origin = typing.get_origin(kind)
        if origin is tuple and isinstance(value, list) and all(type(v) is int for v in value):
            return tuple(value)
        if kind is float and type(value) in (int, float):
            return float(value)
        if kind in (int, str, bool) and type(value) is kind:
            return value
    names = " or ".join(getattr(kind, "__name__", str(kind)) for kind in allowed)
    raise ValueError(f"{path}: {key} must be {names}, got {value!r}")
