"""Shared fixtures: a real mosquitto broker per test (marked ``broker``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from broker import MOSQUITTO, Mosquitto


@pytest.fixture
def mosquitto(tmp_path: Path) -> Iterator[Mosquitto]:
    """A broker on a free loopback port (anonymous, TCP_NODELAY), stopped by PID after."""
    if MOSQUITTO is None:
        pytest.skip("mosquitto is not installed")
    broker = Mosquitto(tmp_path).start()
    try:
        yield broker
    finally:
        broker.stop()
