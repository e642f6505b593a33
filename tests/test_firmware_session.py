"""The host SDK against the firmware's device session: robotkit.devices.remote over
robotkit's serial transport, on a pseudo-terminal, talking to firmware/lib's Session, console
and serial framing (firmware/check/board_host.cpp, a pendulum board over a crude plant).

This is the board's protocol side end to end, without a board: what the twin served by
``robotkit sim-device`` shows the host, the firmware must show it too.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import tty
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from _firmware import ROOT, build_host_program

from robotkit.devices.base import DeviceError
from robotkit.devices.remote import RemoteDevice, RemoteOptions
from robotkit.devices.transports.serial import FdStream, SerialTransport
from robotkit.mcu import SafetyFlag
from robotkit.robots.base import DiscreteAction
from robotkit.robots.pendulum import PENDULUM


@pytest.fixture
def board() -> Iterator[SerialTransport]:
    if shutil.which("g++") is None or shutil.which("make") is None:
        pytest.skip("g++ or make is not installed")
    yield from serve_on_a_pty(build_host_program("board-host", "board_host"))


def serve_on_a_pty(program: Path) -> Iterator[SerialTransport]:
    master, slave = os.openpty()
    tty.setraw(slave)
    process = subprocess.Popen([str(program)], stdin=slave, stdout=slave, close_fds=True)
    os.close(slave)
    transport = SerialTransport(FdStream(master), "pty board-host")
    try:
        yield transport
    finally:
        process.terminate()
        process.wait(timeout=10)
        transport.close()


def test_the_host_sdk_drives_the_firmware_session(board: SerialTransport) -> None:
    options = RemoteOptions(servo_stop_ms=200, control_period_s=0.03)
    device = RemoteDevice(PENDULUM, board, options=options)
    try:
        first = device.reset(seed=3)
        assert first.observation.shape == (6,)
        assert first.ack_seq == -1  # no action applied yet this episode
        assert not first.safety & SafetyFlag.SERVO_STOP  # the pause is over
        set_points = []
        for _ in range(12):
            reading = device.step(np.array([0.5], dtype=np.float32))
            assert reading.ack_seq == device._action_seq
            set_points.append(float(reading.observation[5]))
        # the exponential filter (alpha 0.5) walks the set point towards the action
        assert set_points[-1] == pytest.approx(0.5, abs=0.01)
        assert set_points[0] < set_points[-1]
        assert device.dropped_frames == 0
        # a second episode: the servo stops again, then the filter starts from the held pose
        again = device.reset()
        assert again.ack_seq == -1
        assert device.codec.rejected_total == 0
    finally:
        device.close()  # SAFE_STOP, acknowledged by the board


def _with_steps(fast: float, slow: float) -> object:
    names = [action.name for action in PENDULUM.discrete_actions]
    steps = (-fast, -slow, 0.0, slow, fast)
    actions = tuple(DiscreteAction(n, d) for n, d in zip(names, steps, strict=True))
    return dataclasses.replace(PENDULUM, discrete_actions=actions)


def test_the_firmware_executes_the_discrete_table_the_host_sends(board: SerialTransport) -> None:
    # steps that are not the firmware's own (±0.5 / ±0.1): the host must have sent them
    spec = _with_steps(0.3, 0.02)
    options = RemoteOptions(servo_stop_ms=100, control_period_s=0.03)
    device = RemoteDevice(spec, board, discrete=True, options=options)  # type: ignore[arg-type]
    try:
        held = float(device.reset(seed=1).observation[5])
        after = float(device.step(np.int64(4)).observation[5])  # right fast
        assert after - held == pytest.approx(0.15, abs=2e-3)  # 0.3, filtered once (alpha 0.5)
        assert device.codec.rejected_total == 0
    finally:
        device.close()


def _firmware_before_the_table(out: Path) -> Path | None:
    """The firmware of protocol version 2 (the commit before ACTION_TABLE), built here."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        return None
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", VERSION_2_COMMIT, "firmware", "tests/vectors"],
        capture_output=True,
        check=False,
    )
    if archive.returncode != 0:  # a shallow clone without that commit
        return None
    subprocess.run(["tar", "-x", "-C", str(out)], input=archive.stdout, check=True)
    built = subprocess.run(
        ["make", "-j2", "-C", str(out / "firmware"), "board-host", f"BUILD={out / 'build'}"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert built.returncode == 0, built.stderr[-2000:]
    return out / "build" / "native" / "board_host"


VERSION_2_COMMIT = "c340e11"
"""The last commit whose firmware speaks protocol version 2 (no ACTION_TABLE)."""


@pytest.mark.slow
def test_a_board_older_than_the_table_is_named_not_driven(tmp_path: Path) -> None:
    if shutil.which("g++") is None or shutil.which("make") is None:
        pytest.skip("g++ or make is not installed")
    program = _firmware_before_the_table(tmp_path)
    if program is None:
        pytest.skip(f"no git history with {VERSION_2_COMMIT} (a shallow clone)")
    options = RemoteOptions(servo_stop_ms=100, command_timeout_s=0.5)
    for discrete in (False, True):
        transports = serve_on_a_pty(program)
        transport = next(transports)
        try:
            if not discrete:  # everything version 2 had still works with it
                device = RemoteDevice(PENDULUM, transport, options=options)
                assert device.reset().observation.shape == (6,)
                device.close()
                continue
            with pytest.raises(DeviceError, match="predates protocol version 3") as refused:
                RemoteDevice(PENDULUM, transport, discrete=True, options=options)
            assert "robotkit flash" in str(refused.value)
        finally:
            transports.close()
