"""Envs over a pseudo-terminal: COBS + CRC framing, resync after garbage, a silent line."""

from __future__ import annotations

from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest

import robotkit  # noqa: F401 - registers the envs
from robotkit.devices import DeviceError, DeviceTimeout, make_device
from robotkit.devices.server import DeviceServer, ServerThread
from robotkit.devices.transports.serial import PtyEndpoint
from robotkit.devices.twin import make_twin
from robotkit.robots.pendulum import PENDULUM


@pytest.fixture
def pty_server() -> Iterator[tuple[DeviceServer, str]]:
    endpoint = PtyEndpoint()
    twin = make_twin(PENDULUM, "twin", discrete=False)
    with ServerThread(DeviceServer(twin, endpoint.transport(), lockstep=True)) as server:
        yield server, endpoint.path


def test_env_steps_over_a_pty(pty_server: tuple[DeviceServer, str]) -> None:
    server, path = pty_server
    remote = gym.make("robotkit/Pendulum-v0", device=f"serial://{path}?period=0&timeout=2")
    local = gym.make("robotkit/Pendulum-v0")
    try:
        np.testing.assert_array_equal(remote.reset(seed=5)[0], local.reset(seed=5)[0])
        for value in np.linspace(-1, 1, 12, dtype=np.float32):
            action = np.array([value], np.float32)
            obs_r, _, _, _, info = remote.step(action)
            obs_l, *_ = local.step(action)
            np.testing.assert_array_equal(obs_r, obs_l)
        assert info["dropped_frames_total"] == 0
    finally:
        remote.close()
        local.close()
    assert server.stats.actions == 12


def test_garbage_on_the_line_is_counted_and_both_ends_resync(
    pty_server: tuple[DeviceServer, str],
) -> None:
    server, path = pty_server
    device = make_device(PENDULUM, f"serial://{path}?period=0&timeout=2")
    try:
        device.reset(seed=0)
        rng = np.random.default_rng(2)
        host_stream = device.transport.stream  # type: ignore[attr-defined]
        device_stream = server.transport.stream  # type: ignore[attr-defined]
        for _ in range(5):
            garbage = rng.integers(0, 256, 300).astype(np.uint8).tobytes()
            host_stream.write(garbage + b"\x00")  # host -> device
            device_stream.write(garbage[::-1] + b"\x00")  # device -> host
            reading = device.step(np.zeros(1, np.float32))
            assert reading.ack_seq == device._action_seq  # type: ignore[attr-defined]
        host_rejects = device.codec.rejected_total + device.transport.framer.rejected_total  # type: ignore[attr-defined]
        server_rejects = (
            server.codec.rejected_total + server.transport.framer.rejected_total  # type: ignore[attr-defined]
        )
        assert host_rejects > 0
        assert server_rejects > 0
        assert server.stats.actions == 5
    finally:
        device.close()


def test_a_silent_line_gives_a_clear_timeout() -> None:
    endpoint = PtyEndpoint()  # nobody serves the other side
    transport = endpoint.transport()
    try:
        with pytest.raises(DeviceTimeout, match="no answer to PING"):
            make_device(PENDULUM, f"serial://{endpoint.path}?command_timeout=0.2")
    finally:
        transport.close()


def test_a_missing_port_is_a_clear_error() -> None:
    with pytest.raises(DeviceError, match="cannot open serial port"):
        make_device(PENDULUM, "serial:///dev/robotkit-no-such-port")


def test_real_time_over_a_pty() -> None:
    endpoint = PtyEndpoint()
    twin = make_twin(PENDULUM, "twin", discrete=False)
    server = DeviceServer(twin, endpoint.transport(), lockstep=False, stream_period_s=0.01)
    with ServerThread(server):
        device = make_device(
            PENDULUM, f"serial://{endpoint.path}?period=0.03&timeout=1&servo_stop_ms=0"
        )
        try:
            device.reset(seed=0)
            readings = [device.step(np.zeros(1, np.float32)) for _ in range(5)]
        finally:
            device.close()
    assert [r.ack_seq for r in readings] == [1, 2, 3, 4, 5]
    assert server.stats.observations > 5
