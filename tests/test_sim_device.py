"""``robotkit sim-device`` and ``robotkit calibrate`` end to end (subprocess and CliRunner)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from _loopback import Loopback
from broker import MOSQUITTO, Mosquitto, free_port
from click.testing import CliRunner

from robotkit.cli import main
from robotkit.devices import Device, DeviceError, make_device
from robotkit.devices.server import ServerThread, open_server
from robotkit.robots import get_robot
from robotkit.robots.pendulum import PENDULUM


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "robotkit", "sim-device", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _stop(process: subprocess.Popen[str]) -> str:
    if process.poll() is None:
        os.kill(process.pid, signal.SIGTERM)
    try:
        _, err = process.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        os.kill(process.pid, signal.SIGKILL)
        _, err = process.communicate()
    return err


def _connect(url: str, timeout_s: float = 20.0) -> object:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return make_device(PENDULUM, url)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


@pytest.mark.broker
def test_sim_device_over_mqtt_cli(mosquitto: Mosquitto) -> None:
    process = _start("pendulum", "--mqtt", mosquitto.url(), "--lockstep")
    try:
        device = _connect(mosquitto.url(query="period=0&timeout=2&command_timeout=0.5"))
        try:
            device.reset(seed=0)  # type: ignore[attr-defined]
            for _ in range(5):
                reading = device.step(np.zeros(1, np.float32))  # type: ignore[attr-defined]
            assert reading.ack_seq == 5
        finally:
            device.close()  # type: ignore[attr-defined]
    finally:
        err = _stop(process)
    assert "5 actions" in err
    assert process.returncode == 0


def _served_over_pty(process: subprocess.Popen[str]) -> Device:
    """The device a ``sim-device --serial --lockstep`` process serves, on the pty it names."""
    assert process.stdout is not None
    line = process.stdout.readline()
    assert line.startswith("serial port: "), line
    path = line.split(": ", 1)[1].strip()
    return make_device(PENDULUM, f"serial://{path}?period=0&timeout=2&command_timeout=5")


def test_sim_device_over_a_pty_cli() -> None:
    process = _start("pendulum", "--serial", "--lockstep")
    try:
        device = _served_over_pty(process)
        try:
            device.reset(seed=0)
            assert device.step(np.zeros(1, np.float32)).ack_seq == 1
        finally:
            device.close()
    finally:
        err = _stop(process)
    assert "1 actions" in err


def test_sim_device_serves_every_preset_the_twin_has() -> None:
    """--twin takes the twin's presets (randomized was missing from a hard-coded list), and
    the serving line names what is served."""
    process = _start("pendulum", "--serial", "--lockstep", "--twin", "randomized")
    try:
        device = _served_over_pty(process)
        try:
            acks = []
            for seed in (0, 1):
                device.reset(seed=seed)
                acks.append(device.step(np.zeros(1, np.float32)).ack_seq)
            assert acks == [1, 2]
        finally:
            device.close()
    finally:
        err = _stop(process)
    assert "serving the pendulum twin twin://randomized (lockstep)" in err, err


def test_duration_bounds_the_wait_for_a_broker_that_never_answers() -> None:
    """Nothing listens on the port: it used to retry for ever, --duration or not."""
    started = time.monotonic()
    process = _start("pendulum", "--mqtt", f"mqtt://127.0.0.1:{free_port()}/p-01",
                     "--duration", "0.5")  # fmt: skip
    try:
        _, err = process.communicate(timeout=30)
    finally:
        _stop(process)
    assert time.monotonic() - started < 15
    assert process.returncode == 1
    lines = err.strip().splitlines()
    assert lines[0].endswith("(retrying for up to 0.5 s)"), err
    assert lines[-1].startswith("Error: the MQTT broker at mqtt://127.0.0.1:"), err
    assert lines[-1].endswith("did not answer within 0.5 s (--duration)"), err
    assert len(lines) == 2 and "Traceback" not in err


@pytest.mark.slow
@pytest.mark.broker
def test_duration_counts_the_wait_for_a_broker_that_comes_late(tmp_path: Path) -> None:
    """The broker starts a second after the twin: it connects, serves, and stops when the
    whole --duration is up, not that long after connecting."""
    if MOSQUITTO is None:
        pytest.skip("mosquitto is not installed")
    broker = Mosquitto(tmp_path)
    started = time.monotonic()
    process = _start("pendulum", "--mqtt", broker.url(), "--lockstep", "--duration", "6")
    try:
        time.sleep(1.0)
        broker.start()
        _, err = process.communicate(timeout=30)
        elapsed = time.monotonic() - started
    finally:
        _stop(process)
        broker.stop()
    assert process.returncode == 0, err
    assert "serving the pendulum twin" in err and "stopped:" in err
    assert 6 <= elapsed < 6 + 4, elapsed


def test_sim_device_needs_one_transport() -> None:
    result = CliRunner().invoke(main, ["sim-device", "pendulum"])
    assert result.exit_code != 0
    assert "give one of --mqtt URL or --serial" in result.output


@pytest.fixture
def offset_server(mosquitto: Mosquitto) -> Iterator[Mosquitto]:
    server, _ = open_server(
        "pendulum", mqtt_url=mosquitto.url(), lockstep=True, encoder_mount_offset_counts=37.0
    )
    with ServerThread(server):
        yield mosquitto


@pytest.mark.broker
def test_calibrate_zeroes_a_misplaced_encoder(offset_server: Mosquitto, tmp_path: object) -> None:
    url = offset_server.url(query="period=0&timeout=2")
    saved = f"{tmp_path}/pendulum-01.json"
    result = CliRunner().invoke(
        main, ["calibrate", "pendulum", "--device", url, "--yes", "--save", saved]
    )
    assert result.exit_code == 0, result.output
    assert "encoder_offset_counts=0" in result.output.splitlines()[0]
    from robotkit.calibration import CalibrationRecord

    record = CalibrationRecord.load(saved)
    assert record.values["encoder_offset_counts"] == pytest.approx(37.0, abs=3.0)
    device = make_device(PENDULUM, url)
    try:  # the device now reads hanging as π again
        device.reset(seed=0)
        hold = np.array([0.0], np.float32)
        obs = np.array([device.step(hold).observation[:2] for _ in range(100)]).mean(axis=0)
        assert abs(abs(np.arctan2(obs[1], obs[0])) - np.pi) < 3.0 / 1024 * 2 * np.pi
    finally:
        device.close()
    shown = CliRunner().invoke(main, ["calibrate", "pendulum", "--device", url, "--show"])
    assert f"encoder_offset_counts={record.values['encoder_offset_counts']:g}" in shown.output


@pytest.mark.broker
def test_calibrate_without_a_device_is_one_line(mosquitto: Mosquitto) -> None:
    result = CliRunner().invoke(
        main,
        ["calibrate", "pendulum", "--device", mosquitto.url(query="command_timeout=0.2"), "--yes"],
    )
    assert result.exit_code == 1
    assert result.output.startswith("Error: ") and "no answer to PING" in result.output
    assert len(result.output.strip().splitlines()) == 1


@pytest.mark.broker
@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "real-time"])
def test_quadruped_served_over_mqtt(mosquitto: Mosquitto, lockstep: bool) -> None:
    try:
        spec = get_robot("quadruped")
        server, _ = open_server(
            "quadruped", mqtt_url=mosquitto.url("quad-01"), lockstep=lockstep, stream_period_s=0.01
        )
    except (ImportError, ValueError) as error:
        pytest.skip(f"quadruped twin not available: {error}")
    query = "period=0&timeout=5" if lockstep else "period=0.05&timeout=2&servo_stop_ms=0"
    with ServerThread(server):
        device = make_device(spec, mosquitto.url("quad-01", query=query + "&alpha=0.75"))
        try:
            first = device.reset(seed=0)
            assert first.observation.shape == (13,)
            reading = device.step(np.zeros(8, np.float32))
            assert reading.observation.shape == (13,) and reading.ack_seq == 1
            device.reset(seed=1)  # a board keeps CONFIGURE's alpha for every servo
            assert [f.alpha for f in server.twin.mcu.filters] == [0.75] * 8  # type: ignore[attr-defined]
        finally:
            device.close()


def test_calibrate_needs_a_board() -> None:
    result = CliRunner().invoke(main, ["calibrate", "pendulum", "--device", "twin", "--yes"])
    assert result.exit_code == 1
    assert "calibrate talks to a board" in result.output


@pytest.mark.broker
def test_the_wrong_robot_is_named(mosquitto: Mosquitto) -> None:
    try:
        server, _ = open_server("quadruped", mqtt_url=mosquitto.url("quad-01"), lockstep=True)
    except (ImportError, ValueError) as error:
        pytest.skip(f"quadruped twin not available: {error}")
    with ServerThread(server), pytest.raises(DeviceError, match="is a quadruped, not a pendulum"):
        make_device(PENDULUM, mosquitto.url("quad-01"))


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "real-time"])
def test_valid_crc_packets_with_random_content_never_crash_the_server(lockstep: bool) -> None:
    from robotkit.devices.server import DeviceServer
    from robotkit.devices.twin import make_twin
    from robotkit.protocol import Codec, MessageId, RobotKind, StartEpisode, crc16

    transport = Loopback()
    server = DeviceServer(make_twin(PENDULUM, "twin", False), transport, lockstep=lockstep)
    codec = Codec(RobotKind.PENDULUM)
    rng = np.random.default_rng(4)
    ids = [m.value for m in MessageId] + [0, 0x7F, 0xFF]
    try:
        server.handle(codec.encode(StartEpisode(0), seq=1))
        for seq in range(2, 1500):
            payload = rng.integers(0, 256, rng.integers(0, 40)).astype(np.uint8).tobytes()
            kind = 1 if rng.random() < 0.95 else int(rng.integers(0, 4))
            raw = bytes([1, kind, int(rng.choice(ids)), 0]) + seq.to_bytes(4, "little")
            raw += b"\xff" * 4 + bytes(8) + len(payload).to_bytes(2, "little") + bytes(2)
            raw += payload
            server.handle(raw + crc16(raw).to_bytes(2, "little"))  # header right, body random
    finally:
        server.close()
    assert server.codec.accepted > 50
    assert server.codec.rejected_total > 500
    replies = [codec.decode(packet) for packet in transport.sent]
    assert all(reply is not None for reply in replies)  # everything it said was well formed
