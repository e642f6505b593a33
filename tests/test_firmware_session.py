"""The host SDK against the firmware's device session: robotkit.devices.remote over
robotkit's serial transport, on a pseudo-terminal, talking to firmware/lib's Session, console
and serial framing (firmware/check/board_host.cpp, a pendulum board over a crude plant).

This is the board's protocol side end to end, without a board: what the twin served by
``robotkit sim-device`` shows the host, the firmware must show it too.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tty
from collections.abc import Iterator

import numpy as np
import pytest
from _firmware import build_host_program

from robotkit.devices.remote import RemoteDevice, RemoteOptions
from robotkit.devices.transports.serial import FdStream, SerialTransport
from robotkit.mcu import SafetyFlag
from robotkit.robots.pendulum import PENDULUM


@pytest.fixture
def board() -> Iterator[SerialTransport]:
    if shutil.which("g++") is None or shutil.which("make") is None:
        pytest.skip("g++ or make is not installed")
    program = build_host_program("board-host", "board_host")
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
