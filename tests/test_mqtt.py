"""Envs over a real mosquitto: the twin served as a device, garbage, a killed broker, auth."""

from __future__ import annotations

import dataclasses
import itertools
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from broker import Mosquitto

import robotkit  # noqa: F401 - registers the envs
from robotkit.devices import DeviceError, DeviceTimeout, make_device
from robotkit.devices.remote import make_mqtt_device
from robotkit.devices.server import DeviceServer, ServerThread
from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport
from robotkit.devices.twin import make_twin
from robotkit.robots.base import DiscreteAction, RobotSpec
from robotkit.robots.pendulum import PENDULUM

pytestmark = pytest.mark.broker

FAST = "period=0&timeout=2"


def serve(url: str, lockstep: bool = True, **kwargs: object) -> ServerThread:
    twin = make_twin(PENDULUM, "twin", discrete=False)
    transport = MqttTransport(MqttAddress.parse(url), role="device")
    return ServerThread(DeviceServer(twin, transport, lockstep=lockstep, **kwargs))  # type: ignore[arg-type]


@pytest.fixture
def served(mosquitto: Mosquitto) -> Iterator[DeviceServer]:
    with serve(mosquitto.url()) as server:
        yield server


def test_env_over_mqtt_matches_the_in_process_twin(
    mosquitto: Mosquitto, served: DeviceServer
) -> None:
    remote = gym.make("robotkit/Pendulum-v0", device=mosquitto.url(query=FAST))
    local = gym.make("robotkit/Pendulum-v0")
    try:
        obs_r, info = remote.reset(seed=3)
        obs_l, _ = local.reset(seed=3)
        np.testing.assert_array_equal(obs_r, obs_l)
        rng = np.random.default_rng(0)
        for _ in range(15):
            action = rng.uniform(-1, 1, 1).astype(np.float32)
            obs_r, reward_r, _, _, info = remote.step(action)
            obs_l, reward_l, _, _, _ = local.step(action)
            np.testing.assert_array_equal(obs_r, obs_l)
            assert reward_r == pytest.approx(reward_l)
        for key in ("latency_ms", "missed_deadline", "dropped_frames", "period_ms"):
            assert key in info
        assert info["dropped_frames_total"] == 0
        assert remote.observation_space == local.observation_space
    finally:
        remote.close()
        local.close()
    assert served.stats.actions == 15
    assert served.stats.episodes == 1
    deadline = time.monotonic() + 2  # PING, STREAM, START_EPISODE, and SAFE_STOP on close
    while served.stats.commands < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert served.stats.commands == 4


def test_discrete_env_over_mqtt(mosquitto: Mosquitto, served: DeviceServer) -> None:
    env = gym.make("robotkit/PendulumDiscrete-v0", device=mosquitto.url(query=FAST))
    try:
        env.reset(seed=1)
        commands = []
        for _ in range(5):
            obs, *_ = env.step(4)  # right fast
            commands.append(float(obs[5]))
        assert commands == sorted(commands) and commands[-1] > commands[0]
    finally:
        env.close()


def _pendulum_with_steps(fast: float, slow: float) -> RobotSpec:
    names = [action.name for action in PENDULUM.discrete_actions]
    steps = (-fast, -slow, 0.0, slow, fast)
    actions = tuple(DiscreteAction(n, d) for n, d in zip(names, steps, strict=True))
    return dataclasses.replace(PENDULUM, discrete_actions=actions)


def test_the_served_twin_keeps_the_hosts_settings_across_episodes(
    mosquitto: Mosquitto, served: DeviceServer
) -> None:
    # a board keeps CONFIGURE's alpha and ACTION_TABLE's steps until it restarts; the twin
    # builds a fresh MCU at each episode and must carry them over
    spec = _pendulum_with_steps(0.3, 0.02)  # not the kit's ±0.5 / ±0.1: the host sent them
    url = mosquitto.url(query=FAST + "&alpha=0.25")
    with make_mqtt_device(spec, url, discrete=True) as device:
        for seed in (1, 2):
            held = float(device.reset(seed=seed).observation[5])
            after = float(device.step(np.int64(4)).observation[5])  # right fast
            assert after - held == pytest.approx(0.3 * 0.25, abs=1e-6)
    assert served.twin.mcu_config.command_deltas == pytest.approx((-0.3, -0.02, 0, 0.02, 0.3))


def test_the_served_twin_refuses_a_bad_table_and_keeps_its_own(
    mosquitto: Mosquitto, served: DeviceServer
) -> None:
    spec = _pendulum_with_steps(1.5, 0.1)
    with pytest.raises(DeviceError, match=r"refused the discrete action table .*BAD_VALUE"):
        make_mqtt_device(spec, mosquitto.url(query=FAST), discrete=True)
    kit_steps = tuple(action.command_delta for action in PENDULUM.discrete_actions)
    assert served.twin.mcu_config.command_deltas == kit_steps


def test_garbage_on_the_topics_is_counted_and_the_device_keeps_serving(
    mosquitto: Mosquitto, served: DeviceServer
) -> None:
    env = gym.make("robotkit/Pendulum-v0", device=mosquitto.url(query=FAST))
    vandal = MqttTransport(MqttAddress.parse(mosquitto.url()), role="host")
    try:
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        sizes = (0, 1, 10, 26, 60, 154, 155, 1000)
        per_side = 2 * sum(1 for size in sizes if size)  # empty payloads are not packets
        for topic in ("action", "cmd", "obs", "event"):  # the device's topics, the host's
            for size in sizes:
                payload = rng.integers(0, 256, size).astype(np.uint8).tobytes()
                vandal.publish_raw(topic, payload, qos=1)
        host_codec = env.unwrapped.device.codec  # type: ignore[attr-defined]
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and (
            sum(served.stats.rejected.values()) < per_side or host_codec.rejected_total < per_side
        ):
            env.step(np.zeros(1, np.float32))  # the host decodes what came while it waits
            time.sleep(0.005)
        assert sum(served.stats.rejected.values()) == per_side
        assert host_codec.rejected_total == per_side
        actions = served.stats.actions
        env.step(np.zeros(1, np.float32))  # still serving
        assert served.stats.actions == actions + 1
    finally:
        vandal.close()
        env.close()


def test_killing_the_broker_mid_episode_raises_device_timeout(
    mosquitto: Mosquitto, served: DeviceServer
) -> None:
    env = gym.make("robotkit/Pendulum-v0", device=mosquitto.url(query=FAST))
    try:
        env.reset(seed=0)
        env.step(np.zeros(1, np.float32))
        mosquitto.kill()
        started = time.monotonic()
        with pytest.raises(DeviceTimeout, match=r"broker|acknowledged"):
            for _ in range(5):
                env.step(np.zeros(1, np.float32))
        assert time.monotonic() - started < 3
    finally:
        env.close()


def test_a_silent_device_gives_a_clear_timeout(mosquitto: Mosquitto) -> None:
    with pytest.raises(DeviceTimeout, match="no answer to PING"):
        make_device(PENDULUM, mosquitto.url(query="command_timeout=0.3"))


def test_a_device_that_goes_silent_mid_episode(mosquitto: Mosquitto) -> None:
    thread = serve(mosquitto.url())
    server = thread.__enter__()
    env = gym.make("robotkit/Pendulum-v0", device=mosquitto.url(query="period=0&timeout=0.3"))
    try:
        env.reset(seed=0)
        thread.__exit__(None, None, None)
        with pytest.raises(DeviceTimeout, match="went silent"):
            env.step(np.zeros(1, np.float32))
    finally:
        env.close()
    assert server.stats.actions == 0


def test_no_broker_is_a_clear_error(tmp_path: Path) -> None:
    from broker import free_port

    with pytest.raises(DeviceError, match="cannot reach the MQTT broker"):
        make_device(PENDULUM, f"mqtt://127.0.0.1:{free_port()}/pendulum-01")


def test_wrong_password_is_refused_clearly(tmp_path: Path) -> None:
    broker = Mosquitto(tmp_path, users={"robot": "s3cret"}).start()
    try:
        with pytest.raises(DeviceError, match=r"refused the connection.*user name and password"):
            make_device(PENDULUM, broker.url(credentials="robot:wrong"))
        with serve(broker.url(credentials="robot:s3cret")):
            device = make_device(PENDULUM, broker.url(credentials="robot:s3cret", query=FAST))
            try:
                device.reset(seed=0)
                device.step(np.zeros(1, np.float32))
            finally:
                device.close()
    finally:
        broker.stop()


def test_real_time_mode_streams_on_its_own_clock(mosquitto: Mosquitto) -> None:
    with serve(mosquitto.url(), lockstep=False, stream_period_s=0.01) as server:
        query = "period=0.03&timeout=1&servo_stop_ms=300"
        device = make_device(PENDULUM, mosquitto.url(query=query))
        try:
            started = time.monotonic()
            first = device.reset(seed=0)
            assert time.monotonic() - started >= 0.3  # the servo stop, in wall time
            readings = [device.step(np.zeros(1, np.float32)) for _ in range(10)]
        finally:
            device.close()
    assert [r.ack_seq for r in readings] == list(range(1, 11))
    times = [first.device_time_us] + [r.device_time_us for r in readings]
    assert all(b > a for a, b in itertools.pairwise(times))
    assert server.stats.observations > 10  # it streamed between the actions too
    assert all("latency_ms" in r.timing for r in readings)


def test_status_is_retained_with_last_will(mosquitto: Mosquitto) -> None:
    thread = serve(mosquitto.url())
    thread.__enter__()
    device = make_device(PENDULUM, mosquitto.url(query=FAST))
    try:
        deadline = time.monotonic() + 2
        while device.transport.device_status != "online" and time.monotonic() < deadline:  # type: ignore[attr-defined]
            time.sleep(0.01)
        assert device.transport.device_status == "online"  # type: ignore[attr-defined]
        thread.__exit__(None, None, None)
        deadline = time.monotonic() + 2
        while device.transport.device_status != "offline" and time.monotonic() < deadline:  # type: ignore[attr-defined]
            time.sleep(0.01)
        assert device.transport.device_status == "offline"  # type: ignore[attr-defined]
    finally:
        device.close()


def test_bad_urls_are_clear(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="robot-id"):
        MqttAddress.parse("mqtt://127.0.0.1:1883/")
    with pytest.raises(ValueError, match="unknown device URL parameter"):
        make_device(PENDULUM, "mqtt://127.0.0.1:1/pendulum-01?nope=1")
    address = MqttAddress.parse("mqtts://u%40x:p%3Aw@broker.local/pendulum-02?ca=/tmp/ca.pem")
    assert (address.username, address.password, address.port) == ("u@x", "p:w", 8883)
    assert address.tls and address.ca_file == "/tmp/ca.pem"
    monkeypatch.setenv("ROBOTKIT_MQTT_PASSWORD", "from-env")
    assert MqttAddress.parse("mqtt://robot@h/p-01").password == "from-env"
    assert MqttAddress.parse("mqtt://h/p-01").password is None


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl for a test certificate")
def test_tls_with_a_ca_file_and_without(tmp_path: Path) -> None:
    broker = Mosquitto(tmp_path, tls=True).start()
    try:
        with pytest.raises(DeviceError, match=r"cannot reach the MQTT broker.*certificate"):
            make_device(PENDULUM, broker.url(query="command_timeout=0.5"))
        with serve(broker.url(query=f"ca={broker.ca_file}")):
            device = make_device(PENDULUM, broker.url(query=f"ca={broker.ca_file}&{FAST}"))
            try:
                device.reset(seed=0)
                assert device.step(np.zeros(1, np.float32)).ack_seq == 1
            finally:
                device.close()
    finally:
        broker.stop()


def test_both_ends_reconnect_after_the_broker_restarts(mosquitto: Mosquitto) -> None:
    with serve(mosquitto.url()) as server:
        device = make_device(PENDULUM, mosquitto.url(query="period=0&timeout=1"))
        try:
            device.reset(seed=0)
            mosquitto.kill()
            with pytest.raises(DeviceTimeout):
                device.step(np.zeros(1, np.float32))
            mosquitto.start()  # same port; paho retries with backoff (1 s, doubling to 8 s)
            deadline = time.monotonic() + 15
            transports = (server.transport, device.transport)  # type: ignore[attr-defined]
            while any(t.link_error() for t in transports) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert server.transport.reconnects == 1  # type: ignore[attr-defined]
            assert device.transport.reconnects == 1  # type: ignore[attr-defined]
            device.reset(seed=0)  # the same env goes on with a new episode
            assert device.step(np.zeros(1, np.float32)).ack_seq >= 1
        finally:
            device.close()
