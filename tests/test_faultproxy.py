"""bench/faultproxy.py, the soak bench's degraded link: it delays, stalls and drops, and
delivers what it forwards intact and in order."""

from __future__ import annotations

import socket
import socketserver
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from broker import free_port

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from faultproxy import FaultProxy


class Echo(socketserver.BaseRequestHandler):
    def handle(self) -> None:
        while data := self.request.recv(65536):
            self.request.sendall(data)


@pytest.fixture
def echo_port() -> Iterator[int]:
    server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Echo)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server.server_address[1]
    server.shutdown()
    server.server_close()


def connect(port: int, label: str) -> socket.socket:
    """A client whose first bytes name it, as an MQTT CONNECT carries its client id."""
    client = socket.create_connection(("127.0.0.1", port), timeout=5.0)
    client.sendall(f"robotkit-{label}-1;".encode())
    expected = len(f"robotkit-{label}-1;")
    received = b""
    while len(received) < expected:
        received += client.recv(65536)
    return client


def receive(client: socket.socket, size: int) -> bytes:
    data = b""
    while len(data) < size:
        chunk = client.recv(65536)
        if not chunk:
            break
        data += chunk
    return data


def test_what_it_forwards_arrives_intact_in_order_and_late(echo_port: int) -> None:
    proxy = FaultProxy(free_port(), echo_port, delay_s=0.02, jitter_s=0.01).start()
    try:
        client = connect(proxy.listen_port, "host")
        message = b"".join(i.to_bytes(2, "big") for i in range(500))
        started = time.monotonic()
        for start in range(0, len(message), 100):  # ten chunks, each held 10-30 ms each way
            client.sendall(message[start : start + 100])
        assert receive(client, len(message)) == message
        assert time.monotonic() - started >= 2 * 0.01  # there and back, each at least 10 ms
        assert proxy.labels() == ["host"]
        client.close()
    finally:
        proxy.close()


def test_a_stall_holds_traffic_and_a_drop_resets_only_its_label(echo_port: int) -> None:
    proxy = FaultProxy(free_port(), echo_port, delay_s=0.0, jitter_s=0.0).start()
    try:
        host, device = connect(proxy.listen_port, "host"), connect(proxy.listen_port, "device")
        proxy.stall(0.3)
        time.sleep(0.05)  # the stall is set on the proxy's own loop
        started = time.monotonic()
        device.sendall(b"held")
        assert receive(device, 4) == b"held"
        assert time.monotonic() - started >= 0.2
        assert proxy.drop("host") == 1
        host.settimeout(5.0)
        with pytest.raises((ConnectionResetError, BrokenPipeError)):
            host.sendall(b"x")
            if not host.recv(1):  # an orderly close instead of a reset also ends the link
                raise ConnectionResetError
        host.close()
        device.sendall(b"still here")
        assert receive(device, 10) == b"still here"
        assert proxy.stats.dropped == 1 and proxy.stats.stalls == 1
        device.close()
    finally:
        proxy.close()
