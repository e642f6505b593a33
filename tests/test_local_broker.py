"""``robotkit.devices.local_broker``: the mosquitto the tests, benches and examples start."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from robotkit.devices.local_broker import LocalBroker, find_mosquitto, free_port

pytestmark = pytest.mark.skipif(find_mosquitto() is None, reason="mosquitto is not installed")


def _accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def test_a_broker_listens_once_started_and_not_after_a_kill(tmp_path: Path) -> None:
    """The soak bench's use: SIGKILLed and started again on the same port."""
    port = free_port()
    broker = LocalBroker.on_loopback(tmp_path, port)
    with broker:
        assert _accepts(port)
        broker.kill()
        assert not _accepts(port)
        broker.start()
        assert _accepts(port) and broker.starts == 2
    assert not _accepts(port)


def test_a_config_mosquitto_rejects_is_an_error_saying_why(tmp_path: Path) -> None:
    broker = LocalBroker.on_loopback(tmp_path, lines=["no_such_option 1"])
    with pytest.raises(RuntimeError, match=r"mosquitto exited with .*no_such_option"):
        broker.start(timeout_s=5)
    assert broker.process is None
