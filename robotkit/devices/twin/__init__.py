"""MuJoCo twins with their virtual MCUs, behind the device interface."""

from __future__ import annotations

from typing import Any

from robotkit.devices.base import Device
from robotkit.devices.twin.realism import PRESETS, TwinRealism, preset, realism_for
from robotkit.robots.base import RobotSpec
from robotkit.targets import TwinURL, parse_device


def make_twin(spec: RobotSpec, url: str, discrete: bool, **options: Any) -> Device:
    """The twin of ``spec``'s robot. ``url`` is ``twin`` (default realism),
    ``twin://ideal`` (no noise, quantisation or latency), ``twin://hardware`` (the
    delays and imperfections the paper blames) or ``twin://randomized`` (the default with
    per-episode draws around it); ``options`` may carry ``realism`` (which wins over the
    preset) and ``mcu_config``. Any other preset is a ValueError."""
    try:
        twin = parse_device(url)
    except ValueError:
        twin = None
    if not isinstance(twin, TwinURL):
        raise ValueError(f"not a twin URL: {url!r}")
    if "realism" not in options:
        # realism_for: the quadruped's hardware leaves out the pendulum's deadband and play
        options["realism"] = realism_for(spec.name, twin.name)
    if spec.name == "pendulum":
        from robotkit.devices.twin.pendulum import PendulumTwin

        return PendulumTwin(discrete=discrete, **options)
    if spec.name == "quadruped":
        from robotkit.devices.twin.quadruped import QuadrupedTwin

        return QuadrupedTwin(**options)
    raise ValueError(f"no twin for robot {spec.name!r}")


__all__ = ["PRESETS", "TwinRealism", "make_twin", "preset"]
