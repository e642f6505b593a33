"""MuJoCo twins with their virtual MCUs, behind the device interface."""

from __future__ import annotations

from typing import Any

from robotkit.devices.base import Device
from robotkit.devices.twin.realism import TwinRealism
from robotkit.robots.base import RobotSpec


def make_twin(spec: RobotSpec, url: str, discrete: bool, **options: Any) -> Device:
    """The twin of ``spec``'s robot. ``url`` is ``twin`` or ``twin://ideal`` (no noise,
    quantisation or latency); ``options`` may carry ``realism`` and ``mcu_config``."""
    if url.removeprefix("twin://") == "ideal":
        options.setdefault("realism", TwinRealism.ideal())
    if spec.name == "pendulum":
        from robotkit.devices.twin.pendulum import PendulumTwin

        return PendulumTwin(discrete=discrete, **options)
    if spec.name == "quadruped":
        from robotkit.devices.twin.quadruped import QuadrupedTwin

        return QuadrupedTwin(**options)
    raise ValueError(f"no twin for robot {spec.name!r}")


__all__ = ["TwinRealism", "make_twin"]
