"""Devices: the twin in-process, or a board over MQTT or serial, behind one interface."""

from __future__ import annotations

import importlib
from dataclasses import fields
from os import PathLike
from typing import Any
from urllib.parse import parse_qsl

from robotkit.devices.base import (
    Action,
    Device,
    DeviceError,
    DeviceTimeout,
    DeviceUnreachable,
    Reading,
)
from robotkit.robots.base import RobotSpec
from robotkit.targets import TwinURL, parse_device

# URL scheme -> "module:factory"; factories take (spec, url, discrete, **options).
_FACTORIES = {
    "twin": "robotkit.devices.twin:make_twin",
    "mqtt": "robotkit.devices.remote:make_mqtt_device",
    "mqtts": "robotkit.devices.remote:make_mqtt_device",
    "serial": "robotkit.devices.remote:make_serial_device",
}


def make_device(
    spec: RobotSpec, url: str = "twin", discrete: bool = False, **options: Any
) -> Device:
    """Open the device named by ``url``: ``twin``, ``mqtt://host:port/robot-id`` or
    ``serial:///dev/ttyACM0``. ``options`` go to the device (for the twin: ``realism``).

    A twin URL may carry one unit's calibration errors as a query: ``calibration_seed=N``
    draws them (``TwinRealism.with_calibration_errors``), and any ``TwinRealism`` field can
    be set by name (``twin://ideal?encoder_offset_counts=40&servo_strength=0.3``; a tuple
    field takes comma-separated values).

    ``twin://my-robot.toml`` (a path: ``twin:///abs/my-robot.toml``) loads a realism file
    (``robotkit identify`` writes one), and so does ``realism="my-robot.toml"``; a query
    then changes fields on top of the file's."""
    parsed = parse_device(url)
    scheme = "twin"
    if isinstance(parsed, TwinURL):
        url, options = _twin_options(spec, parsed, options)
    else:
        scheme = parsed.scheme
    module_name, factory_name = _FACTORIES[scheme].split(":")
    factory = getattr(importlib.import_module(module_name), factory_name)
    device: Device = factory(spec, url, discrete, **options)
    return device


def _twin_options(
    spec: RobotSpec, twin: TwinURL, options: dict[str, Any]
) -> tuple[str, dict[str, Any]]:
    """The twin URL without its query or realism file, and ``options`` with the realism
    they name (``realism`` as a path is loaded too)."""
    from robotkit.devices.twin.realism import load_realism_file

    given = options.get("realism")
    if isinstance(given, str | PathLike):
        options = {**options, "realism": load_realism_file(given, spec.name)}
    if twin.realism_file is not None:
        if given is not None:
            raise ValueError(
                f"give the twin's realism once: {twin.url!r} names a file, and so does realism="
            )
        options = {**options, "realism": load_realism_file(twin.realism_file, spec.name)}
        base = "twin"
    else:
        base = twin.base
    if "?" in twin.url:
        return base, _twin_query(spec, twin, options)
    return base, options


def _twin_query(spec: RobotSpec, twin: TwinURL, options: dict[str, Any]) -> dict[str, Any]:
    """``options`` with the realism of ``twin``'s query on top."""
    from robotkit.devices.twin.realism import TwinRealism, realism_for

    url = twin.url
    realism: TwinRealism = options.get("realism") or realism_for(spec.name, twin.name)
    known = {f.name: f for f in fields(TwinRealism)}
    changes: dict[str, Any] = {}
    seed: int | None = None
    for key, text in parse_qsl(twin.query, keep_blank_values=True, strict_parsing=True):
        try:
            if key == "calibration_seed":
                seed = int(text)
            elif key in known:
                changes[key] = _field_value(str(known[key].type), text)
            else:
                raise ValueError(f"unknown twin URL parameter {key!r}")
        except ValueError as error:
            raise ValueError(f"bad twin URL {url!r}: {error}") from None
    if seed is not None:
        servos = spec.action_dim
        realism = realism.with_calibration_errors(spec.name, seed, servos)
    realism = realism.with_changes(**changes)
    return {**options, "realism": realism}


def _field_value(annotation: str, text: str) -> object:
    """A TwinRealism field's value from URL text, by the field's annotation."""
    if annotation.startswith("tuple"):
        parts = [part for part in text.split(",") if part]
        kind = int if "int" in annotation else float
        return tuple(kind(part) for part in parts)
    if annotation == "int":
        return int(text)
    return float(text)


__all__ = [
    "Action",
    "Device",
    "DeviceError",
    "DeviceTimeout",
    "DeviceUnreachable",
    "Reading",
    "make_device",
]
