"""Devices: the twin in-process, or a board over MQTT or serial, behind one interface."""

from __future__ import annotations

import importlib
from typing import Any
from urllib.parse import urlparse

from robotkit.devices.base import Action, Device, DeviceError, DeviceTimeout, Reading
from robotkit.robots.base import RobotSpec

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
    ``serial:///dev/ttyACM0``. ``options`` go to the device (for the twin: ``realism``)."""
    scheme = urlparse(url).scheme or url
    if scheme not in _FACTORIES:
        raise ValueError(
            f"unknown device {url!r}: use 'twin', 'mqtt://host:port/robot-id' or "
            "'serial:///dev/ttyACM0'"
        )
    module_name, factory_name = _FACTORIES[scheme].split(":")
    factory = getattr(importlib.import_module(module_name), factory_name)
    device: Device = factory(spec, url, discrete, **options)
    return device


__all__ = ["Action", "Device", "DeviceError", "DeviceTimeout", "Reading", "make_device"]
