"""The policy on the board over the protocol: a blob uploaded to a served twin (a real pty
from ``robotkit sim-device --serial``, a real mosquitto), MODE onboard, whole episodes run
by the board's runner; the refusals that leave it under host control with its safety loop
running; and ``robotkit run`` with host ONNX against the board runner, episode for episode.
"""

from __future__ import annotations

import os
import re
import signal
import struct
import subprocess
import sys
import time
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from _loopback import Loopback
from broker import MOSQUITTO, Mosquitto
from click.testing import CliRunner

from robotkit.cli import main
from robotkit.devices import make_device
from robotkit.devices.remote import PolicyRefusedError, RemoteDevice
from robotkit.devices.server import DeviceServer, ServerThread, open_server
from robotkit.mcu.core import SafetyFlag
from robotkit.protocol import ControlMode, ErrorCode
from robotkit.robots.pendulum import PENDULUM
from robotkit.runtime.board import HEADER_FORMAT, HEADER_SIZE, BoardPolicy

LOCKSTEP = "period=0&timeout=5&command_timeout=5"


def constant_blob(
    kind: int = 1, obs: int = 6, actions: int = 1, bias: float = 2.0, argmax: bool = False
) -> bytes:
    """A policy blob with no encoder and one linear layer of zero weights: it always outputs
    tanh(bias) (continuous) or the index of the largest bias (discrete). As
    firmware/test/test_policy_session's; the layout is policy.h's."""
    floats = [0.0] * obs + [1.0] * obs  # mean, std
    if not argmax:
        floats += [1.0] * actions + [0.0] * actions  # action scale, bias
    floats += [0.0] * (actions * obs)  # W
    floats += [bias] * actions if not argmax else [float(k == actions - 1) for k in range(actions)]
    payload = struct.pack(f"<{len(floats)}f", *floats)
    widths = [actions] + [0] * 7
    header = struct.pack(
        HEADER_FORMAT, b"RKPL", 1, HEADER_SIZE, kind, int(argmax), 0, 0, obs, actions, 0, 0, 1,
        *widths, b"test", bytes(16), len(payload), zlib.crc32(payload),
    )  # fmt: skip
    return header + struct.pack("<I", zlib.crc32(header)) + payload


def _reheader(blob: bytes, offset: int, value: bytes) -> bytes:
    """``blob`` with header bytes changed and its header CRC made right again."""
    raw = bytearray(blob)
    raw[offset : offset + len(value)] = value
    raw[HEADER_SIZE - 4 : HEADER_SIZE] = struct.pack(
        "<I", zlib.crc32(bytes(raw[: HEADER_SIZE - 4]))
    )
    return bytes(raw)


GOOD = constant_blob()
REFUSED = {
    "bad payload crc": (GOOD[:-3] + bytes([GOOD[-3] ^ 0x40]) + GOOD[-2:], ErrorCode.POLICY_BAD_CRC),
    "bad header crc": (GOOD[:12] + b"\x07" + GOOD[13:], ErrorCode.POLICY_BAD_CRC),
    "wrong robot": (constant_blob(kind=2, obs=13, actions=8), ErrorCode.POLICY_WRONG_ROBOT),
    "wrong shape": (constant_blob(obs=7), ErrorCode.POLICY_WRONG_SHAPE),
    "payload mismatch": (  # CRCs right, one float short of what the shapes need
        _reheader(GOOD[:-4], 68, struct.pack("<II", 80, zlib.crc32(GOOD[HEADER_SIZE:-4]))),
        ErrorCode.POLICY_BAD_FORMAT,
    ),
    "truncated": (GOOD[:-8], ErrorCode.POLICY_TRUNCATED),
    "not a policy": (b"GIF8" + GOOD[4:], ErrorCode.POLICY_BAD_FORMAT),
}


def command_of(reading: object) -> float:
    """The filtered servo set point the pendulum's observation carries (index 5)."""
    return float(reading.observation[5])  # type: ignore[attr-defined]


def check_under_host_control(device: RemoteDevice) -> None:
    """No policy runs: MODE onboard is refused, host actions drive the servo through the
    filter, and the safety loop still halts it at the soft limit."""
    assert device.mode is ControlMode.HOST
    with pytest.raises(PolicyRefusedError) as refused:
        device.set_mode(ControlMode.ONBOARD)
    assert refused.value.code is ErrorCode.NO_POLICY
    start = command_of(device.reset(seed=1))
    first = device.step(np.array([-0.6], np.float32))
    assert command_of(first) == pytest.approx(start + 0.5 * (-0.6 - start), abs=1e-6)
    safety = SafetyFlag.NONE
    for _ in range(12):
        reading = device.step(np.array([-1.0], np.float32))
        safety |= reading.safety
    assert SafetyFlag.ARM_LIMIT in safety and command_of(reading) == pytest.approx(-0.9, abs=1e-6)


def run_on_board(device: RemoteDevice, steps: int = 30) -> list[float]:
    """One lockstep episode with the board's policy in control; the servo set points."""
    commands = [command_of(device.reset(seed=0))]
    acks = []
    for _ in range(steps):
        reading = device.step(np.array([-1.0], np.float32))  # acknowledged, not applied
        acks.append(reading.ack_seq)
        commands.append(command_of(reading))
    assert np.all(np.diff(acks) == 1)
    return commands


def expected_commands(start: float, steps: int, target: float = float(np.tanh(2.0))) -> list:
    """What the filter (alpha 0.5) and the soft limit (0.9) make of a constant action."""
    values = [start]
    for _ in range(steps):
        values.append(min(0.9, values[-1] + 0.5 * (target - values[-1])))
    return values


def upload_switch_episode_and_refusals(device: RemoteDevice) -> None:
    device.upload_policy(GOOD)
    device.set_mode(ControlMode.ONBOARD)
    commands = run_on_board(device)
    assert commands == pytest.approx(expected_commands(commands[0], 30), abs=1e-5)
    # an upload while the policy runs is refused; the policy keeps running
    with pytest.raises(PolicyRefusedError) as busy:
        device.upload_policy(GOOD)
    assert busy.value.code is ErrorCode.POLICY_SEQUENCE
    assert command_of(device.step(np.zeros(1, np.float32))) == pytest.approx(0.9, abs=1e-6)
    device.set_mode(ControlMode.HOST)
    for name, (blob, code) in REFUSED.items():
        with pytest.raises(PolicyRefusedError) as refused:
            device.upload_policy(blob)
        assert refused.value.code is code, name
        check_under_host_control(device)


# -- over a real pty: robotkit sim-device --serial ------------------------------------------
@pytest.fixture
def pty_device() -> Iterator[tuple[str, subprocess.Popen[str]]]:
    process = subprocess.Popen(
        [sys.executable, "-m", "robotkit", "sim-device", "pendulum", "--serial", "--lockstep",
         "--twin", "ideal"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert process.stdout is not None
        line = process.stdout.readline()
        assert line.startswith("serial port: "), line
        yield f"serial://{line.split(': ', 1)[1].strip()}", process
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGTERM)
        process.communicate(timeout=10)


def test_upload_switch_and_refusals_over_a_pty(pty_device: tuple[str, subprocess.Popen[str]]):
    url, process = pty_device
    device = make_device(PENDULUM, f"{url}?{LOCKSTEP}")
    assert isinstance(device, RemoteDevice)
    try:
        upload_switch_episode_and_refusals(device)
    finally:
        device.close()
    os.kill(process.pid, signal.SIGTERM)
    _, err = process.communicate(timeout=10)
    assert "31 on-board policy steps" in err, err  # 30 in the episode, 1 after the busy refusal


def test_robotkit_run_on_board_over_a_pty(
    pty_device: tuple[str, subprocess.Popen[str]], tmp_path: Path
) -> None:
    url, _ = pty_device
    (tmp_path / "policy.rkp").write_bytes(constant_blob(bias=0.3))
    args = ["run", str(tmp_path / "policy.rkp"), "--device", f"{url}?{LOCKSTEP}", "--on-board"]
    done = CliRunner().invoke(main, [*args, "--episodes", "1"])
    assert done.exit_code == 0, done.output
    assert "on board" in done.output and "the board runs the policy" in done.output
    assert "uploading: 0 KiB of 0 KiB (100%" in done.output  # a line, at least at the end
    assert "episode 0: return" in done.output
    (tmp_path / "bad.rkp").write_bytes(REFUSED["wrong robot"][0])
    refused = CliRunner().invoke(
        main, ["run", str(tmp_path / "bad.rkp"), *args[2:], "--robot", "pendulum"]
    )
    assert refused.exit_code != 0 and "wrong robot" in refused.output  # the host checks first


# -- over MQTT: a real mosquitto ----------------------------------------------------------------
@pytest.fixture
def mqtt_server(mosquitto: Mosquitto) -> Iterator[tuple[DeviceServer, Mosquitto]]:
    server, _ = open_server(
        "pendulum", mqtt_url=mosquitto.url(), lockstep=True, twin_url="twin://ideal"
    )
    with ServerThread(server):
        yield server, mosquitto


@pytest.mark.broker
def test_upload_switch_and_refusals_over_mqtt(mqtt_server: tuple[DeviceServer, Mosquitto]):
    server, mosquitto = mqtt_server
    device = make_device(PENDULUM, mosquitto.url(query=LOCKSTEP))
    assert isinstance(device, RemoteDevice)
    try:
        upload_switch_episode_and_refusals(device)
        assert server.policy.mode is ControlMode.HOST and server.policy.policy is None
        device.upload_policy(constant_blob(actions=5, argmax=True))  # discrete: index 4
        device.set_mode(ControlMode.ONBOARD)
        commands = run_on_board(device, steps=10)
        assert commands[-1] > commands[0] + 0.5  # the table's largest step, again and again
    finally:
        device.close()  # SAFE_STOP: back to host control, the policy kept
    deadline = time.monotonic() + 5.0  # close publishes SAFE_STOP; the server takes it later
    while server.policy.mode is not ControlMode.HOST and time.monotonic() < deadline:
        time.sleep(0.01)
    assert server.policy.mode is ControlMode.HOST and server.policy.policy is not None
    assert server.stats.policy_steps >= 40


@pytest.mark.broker
def test_the_board_runs_its_policy_on_its_own_clock(mosquitto: Mosquitto) -> None:
    """Real time: once on board, the twin's tick steps the policy with no host action."""
    server, _ = open_server("pendulum", mqtt_url=mosquitto.url(), stream_period_s=0.01)
    with ServerThread(server):
        device = make_device(PENDULUM, mosquitto.url(query="period=0.01&timeout=2&servo_stop_ms=0"))
        assert isinstance(device, RemoteDevice)
        try:
            device.upload_policy(GOOD)
            device.set_mode(ControlMode.ONBOARD)
            device.reset(seed=0)
            time.sleep(0.5)  # no action sent
            assert server.stats.policy_steps >= 20 and server.stats.actions == 0
            reading = device.step(np.zeros(1, np.float32))  # paced, not applied
            assert command_of(reading) == pytest.approx(0.9, abs=1e-6)
            assert SafetyFlag.WATCHDOG not in reading.safety  # the policy feeds the watchdog
        finally:
            device.close()


def mlp_blob(width: int, seed: int = 0) -> bytes:
    """A float32 pendulum blob with no encoder and random layers 6 → width → width → 1
    (about 4·width² bytes): every chunk of it different."""
    rng = np.random.default_rng(seed)
    obs, widths = 6, (width, width, 1)
    floats = [rng.normal(size=obs), rng.uniform(0.5, 2.0, obs), np.ones(1), np.zeros(1)]
    inputs = obs
    for out in widths:
        floats += [rng.normal(0, inputs**-0.5, out * inputs), rng.normal(0, 0.1, out)]
        inputs = out
    payload = np.concatenate(floats).astype("<f4").tobytes()
    header = struct.pack(
        HEADER_FORMAT, b"RKPL", 1, HEADER_SIZE, 1, 0, 0, 0, obs, 1, 0, 0, len(widths),
        *widths, *[0] * (8 - len(widths)), b"test", bytes(16), len(payload), zlib.crc32(payload),
    )  # fmt: skip
    return header + struct.pack("<I", zlib.crc32(header)) + payload


def same_policy(ours: BoardPolicy, theirs: BoardPolicy) -> bool:
    arrays = ("obs_mean", "obs_std", "action_scale", "action_bias")
    return all(np.array_equal(getattr(ours, n), getattr(theirs, n)) for n in arrays) and all(
        np.array_equal(a, b) and np.array_equal(c, d)
        for (a, c), (b, d) in zip(ours.linear, theirs.linear, strict=True)
    )


@pytest.fixture
def default_mosquitto(tmp_path: Path) -> Iterator[Mosquitto]:
    """mosquitto as a newcomer runs it: its own default, TCP_NODELAY off."""
    if MOSQUITTO is None:
        pytest.skip("mosquitto is not installed")
    broker = Mosquitto(tmp_path, tcp_nodelay=False).start()
    try:
        yield broker
    finally:
        broker.stop()


@pytest.mark.broker
def test_a_large_upload_over_mqtt_completes_fast_and_intact(default_mosquitto: Mosquitto):
    """A 62 KB blob (517 chunks) to a real-time served twin through a mosquitto with Nagle
    on: one chunk per round trip took 46 ms a chunk (24 s; a 1.36 MB blob crawled for
    minutes); chunks in flight take a second or two. The device checks the CRC-32 at
    commit, and what it loaded is the blob, array for array."""
    blob = mlp_blob(120)
    assert len(blob) > 60_000
    server, _ = open_server("pendulum", mqtt_url=default_mosquitto.url(), twin_url="twin://ideal")
    with ServerThread(server):
        device = make_device(PENDULUM, default_mosquitto.url())
        assert isinstance(device, RemoteDevice)
        try:
            seen: list[int] = []
            started = time.perf_counter()
            device.upload_policy(blob, progress=lambda sent, total: seen.append(sent))
            seconds = time.perf_counter() - started
            assert seconds < 10.0, f"{len(blob)} bytes took {seconds:.1f} s"
            assert seen == sorted(seen) and seen[-1] == len(blob)
            loaded = server.policy.policy
            assert loaded is not None
            assert same_policy(loaded, BoardPolicy.from_bytes(blob))
            device.set_mode(ControlMode.ONBOARD)  # and it runs
            device.set_mode(ControlMode.HOST)
        finally:
            device.close()
    print(f"{len(blob)} bytes in {seconds:.2f} s ({len(blob) / seconds / 1024:.0f} KiB/s)")


@pytest.mark.broker
def test_a_refusal_inside_the_window_leaves_nothing_behind(mosquitto: Mosquitto) -> None:
    """Another host restarts the upload midway (POLICY_BEGIN): each chunk then in flight is
    refused (ERROR, then ACK). The upload raises the first refusal and takes every answer
    in flight, so the next command is not handed a stale ERROR; a new upload succeeds."""
    from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport
    from robotkit.protocol import Codec, PolicyBegin, RobotKind

    blob = mlp_blob(64)
    server, _ = open_server(
        "pendulum", mqtt_url=mosquitto.url(), lockstep=True, twin_url="twin://ideal"
    )
    intruder = MqttTransport(MqttAddress.parse(mosquitto.url()), "host")
    begin = Codec(RobotKind.PENDULUM).encode(PolicyBegin(len(GOOD), zlib.crc32(GOOD)), seq=9999)
    with ServerThread(server):
        device = make_device(PENDULUM, mosquitto.url(query=LOCKSTEP))
        assert isinstance(device, RemoteDevice)

        def interject(sent: int, total: int) -> None:
            if 6000 <= sent < 6000 + 120:
                intruder.send(begin)

        try:
            with pytest.raises(PolicyRefusedError) as refused:
                device.upload_policy(blob, progress=interject)
            assert refused.value.code is ErrorCode.POLICY_SEQUENCE
            assert "chunk past the announced size" in str(refused.value)
            device.ping()
            check_under_host_control(device)
            device.upload_policy(blob)
            assert server.policy.policy is not None
            assert same_policy(server.policy.policy, BoardPolicy.from_bytes(blob))
        finally:
            device.close()
            intruder.close()


# -- host ONNX against the board runner, episode for episode ------------------------------------
RETURN = re.compile(r"episode \d+: return\s+(-?[\d.]+)\s+steps (\d+)")


def _returns(output: str) -> list[float]:
    return [float(value) for value, _ in RETURN.findall(output)]


def _steps(output: str) -> int:
    return sum(int(steps) for _, steps in RETURN.findall(output))


@pytest.mark.broker
@pytest.mark.parametrize("weights", ["float32", "int8"])
def test_run_on_board_matches_host_onnx_episode_for_episode(
    mqtt_server: tuple[DeviceServer, Mosquitto], tmp_path: Path, weights: str
) -> None:
    torch = pytest.importorskip("torch")
    from robotkit.agents.policy import build_policy
    from robotkit.export import export_policy
    from robotkit.export.firmware import export_firmware
    from robotkit.train.config import TrainConfig

    torch.manual_seed(1)
    config = TrainConfig(algo="r-td3", hidden=(64, 64), encoder_hidden=32).resolved()
    policy = build_policy(config)
    policy.eval()
    export_policy(policy, tmp_path / "policy.onnx")
    blob, _ = export_firmware(policy, tmp_path / "board", weights)
    server, mosquitto = mqtt_server
    url = mosquitto.url(query=LOCKSTEP)
    common = ["--device", url, "--episodes", "2", "--seed", "3"]
    host = CliRunner().invoke(main, ["run", str(tmp_path / "policy.onnx"), *common])
    assert host.exit_code == 0, host.output
    board = CliRunner().invoke(main, ["run", str(blob), *common, "--on-board"])
    assert board.exit_code == 0, board.output
    host_returns, board_returns = _returns(host.output), _returns(board.output)
    assert len(host_returns) == len(board_returns) == 2
    print(f"{weights}: host ONNX {host_returns}, board runner {board_returns}")
    tolerance = 0.01 if weights == "float32" else 0.05
    for ours, theirs in zip(board_returns, host_returns, strict=True):
        assert ours == pytest.approx(theirs, rel=tolerance, abs=tolerance), weights
    assert server.stats.policy_steps == _steps(board.output) == _steps(host.output)


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "real-time"])
def test_random_policy_messages_never_crash_the_served_board(lockstep: bool) -> None:
    """Valid-CRC version 2 packets with random policy payloads, a good upload among them."""
    from robotkit.devices.twin import make_twin
    from robotkit.protocol import Codec, Mode, PolicyBegin, PolicyChunk, RobotKind, crc16

    transport = Loopback()
    server = DeviceServer(make_twin(PENDULUM, "twin://ideal", False), transport, lockstep=lockstep)
    codec = Codec(RobotKind.PENDULUM)
    rng = np.random.default_rng(22)
    try:
        server.handle(codec.encode(PolicyBegin(len(GOOD), zlib.crc32(GOOD)), seq=1))
        server.handle(codec.encode(PolicyChunk(0, GOOD[:120]), seq=2))
        server.handle(codec.encode(PolicyChunk(120, GOOD[120:]), seq=3))
        server.handle(codec.encode(Mode(ControlMode.ONBOARD), seq=4))  # refused: no commit
        for seq in range(5, 1500):
            payload = rng.integers(0, 256, rng.integers(0, 130)).astype(np.uint8).tobytes()
            message = int(rng.choice([0x10, 0x21, 0x26, 0x27, 0x28, 0x29, 0x2A]))
            raw = bytes([2, 1, message, 0]) + seq.to_bytes(4, "little") + b"\xff" * 4
            raw += bytes(8) + len(payload).to_bytes(2, "little") + bytes(2) + payload
            server.handle(raw + crc16(raw).to_bytes(2, "little"))
    finally:
        server.close()
    replies = [codec.decode(packet) for packet in transport.sent]
    assert all(reply is not None for reply in replies)
    assert server.codec.accepted > 100 and server.codec.rejected["bad_payload"] > 100
    assert server.policy.mode is ControlMode.HOST or server.policy.policy is not None
