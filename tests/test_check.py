"""``robotkit check`` against ``robotkit sim-device``: a healthy twin passes, a weak servo fails."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
from broker import Mosquitto
from click.testing import CliRunner
from test_calibrate import _sim_device

from robotkit.bringup.check import (
    SPIN_PROBE_COUNTS,
    SPIN_PROBES,
    CheckItem,
    check_spin,
    latency_histogram,
    step_response,
)
from robotkit.bringup.served import open_calibrating_server
from robotkit.calibration import CalibrationRecord
from robotkit.cli import main
from robotkit.devices import make_device
from robotkit.devices.server import DeviceServer, ServerThread
from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport
from robotkit.devices.transports.serial import PtyEndpoint
from robotkit.devices.twin import make_twin
from robotkit.devices.twin.pendulum import PendulumTwin
from robotkit.devices.twin.realism import TwinRealism
from robotkit.mcu.pendulum import PendulumMcuConfig
from robotkit.protocol import MessageId
from robotkit.robots.pendulum import PENDULUM

CASES = [
    ("pendulum", "mqtt", "twin", "twin?servo_strength=0.2", "arm servo"),
    ("quadruped", "pty", "twin", "twin?servo_strength=1,1,0.2,1,1,1,1,1", "front_right_hip"),
]


@pytest.mark.broker
@pytest.mark.parametrize(("robot", "transport", "healthy", "weak", "servo"), CASES)
@pytest.mark.parametrize("weakened", [False, True], ids=["healthy", "weak-servo"])
def test_check_passes_a_healthy_twin_and_fails_a_weak_servo(
    robot: str,
    transport: str,
    healthy: str,
    weak: str,
    servo: str,
    weakened: bool,
    mosquitto: Mosquitto,
) -> None:
    twin_url = weak if weakened else healthy
    with _sim_device(robot, transport, twin_url, mosquitto, "--lockstep") as (url, _):
        result = CliRunner().invoke(main, ["check", robot, "--device", url])
        deadline = time.monotonic() + 30
        while "no answer to PING" in result.output and time.monotonic() < deadline:
            time.sleep(0.3)
            result = CliRunner().invoke(main, ["check", robot, "--device", url])
    lines = result.output.splitlines()
    step = next(line for line in lines if f"step {servo}" in line)
    assert result.exit_code == (1 if weakened else 0), result.output
    assert step.startswith("FAIL" if weakened else "PASS"), result.output
    assert lines[-1] == ("FAILED" if weakened else "PASSED")
    assert any("p50" in line and "p95" in line for line in lines)
    failed = [line for line in lines if line.startswith("FAIL ")]
    assert failed == ([step] if weakened else []), result.output  # nothing else fails
    trips = ("end stop", "spin limit") if robot == "pendulum" else ("tilt trip",)
    for trip in trips:
        assert any(line.startswith("PASS") and trip in line for line in lines), result.output


def test_check_fails_a_board_that_does_not_honour_the_spin_limit() -> None:
    """A served twin whose MCU trips only at 1000 rev/s: the encoder-offset probe's jump
    (about 5 rev/s apparent) goes unnoticed, and only the spin item fails."""
    endpoint = PtyEndpoint()
    twin = make_twin(PENDULUM, "twin", False, mcu_config=PendulumMcuConfig(spin_limit_rev_s=1e3))
    with ServerThread(DeviceServer(twin, endpoint.transport(), lockstep=True)):
        url = f"serial://{endpoint.path}?period=0&timeout=5&command_timeout=5"
        result = CliRunner().invoke(main, ["check", "pendulum", "--device", url])
    failed = [line for line in result.output.splitlines() if line.startswith("FAIL ")]
    assert result.exit_code == 1, result.output
    assert len(failed) == 1 and "spin limit" in failed[0] and "SPIN False" in failed[0], failed


README_TWIN = "twin://ideal?calibration_seed=7"
"""The twin the README's bring-up line serves (``robotkit sim-device pendulum --serial
--twin-url ...``): exact sensing, a 2**24-count encoder, one unit's calibration errors."""
LOCKSTEP_SERIAL = "period=0&timeout=5&command_timeout=5"
SPIN_TWINS = [README_TWIN, "twin", "twin://hardware", "twin?encoder_counts=4096"]


def _spin_over_pty(twin: PendulumTwin, lockstep: bool = True) -> CheckItem:
    """``check_spin`` through a real pty against ``twin`` served as a board."""
    endpoint = PtyEndpoint()
    with ServerThread(DeviceServer(twin, endpoint.transport(), lockstep=lockstep)):
        query = LOCKSTEP_SERIAL if lockstep else "timeout=2&servo_stop_ms=0"
        device = make_device(PENDULUM, f"serial://{endpoint.path}?{query}")
        try:
            device.reset(seed=0)
            return check_spin(device, PENDULUM)  # type: ignore[arg-type]
        finally:
            device.close()


def _served_twin(url: str, spin_limit_rev_s: float = 2.0) -> PendulumTwin:
    named = make_device(PENDULUM, url)  # the URL's realism, query included
    realism = named.realism  # type: ignore[attr-defined]
    named.close()
    config = PendulumMcuConfig(spin_limit_rev_s=spin_limit_rev_s)
    twin = make_twin(PENDULUM, "twin", False, realism=realism, mcu_config=config)
    assert isinstance(twin, PendulumTwin)
    return twin


def _assert_the_probes_jump(item: CheckItem) -> None:
    """The reported speed is the probe's 300 counts of 1024 over one 60 ms lockstep period
    (-4.9 rev/s), give or take the pendulum's own swing (under 1 rev/s here)."""
    reported = float(item.figures.split(" at ", 1)[1].split(" rev/s", 1)[0])
    jump = -SPIN_PROBE_COUNTS / 1024 / PENDULUM.control_period_s
    assert reported == pytest.approx(jump, abs=1.0), item.figures


@pytest.mark.parametrize("url", SPIN_TWINS)
def test_the_record_turns_every_twins_encoder_by_the_boards_counts(url: str) -> None:
    """The record's ``encoder_offset_counts`` counts the board's 1024 a turn, whatever the
    twin's own resolution: the ideal twin's 2**24-count encoder took them as its own counts,
    so the spin probe's 300 counts were 0.0007 rev/s and calibrating it changed nothing."""
    twin = _served_twin(url)
    try:
        twin.reset(seed=0)
        rest = np.zeros(1, np.float32)
        before = twin.step(rest).observation
        record = twin.unit.record or CalibrationRecord.default("pendulum")
        twin.install_calibration(record.replace(encoder_offset_counts=SPIN_PROBE_COUNTS))
        after = twin.step(rest).observation
    finally:
        twin.close()
    turned = math.atan2(before[1], before[0]) - math.atan2(after[1], after[0])
    expected = SPIN_PROBE_COUNTS / 1024 * 2 * math.pi
    # one period of the pendulum's own swing (under 1 rev/s here) on top of the probe's turn
    assert math.remainder(turned - expected, 2 * math.pi) == pytest.approx(0, abs=0.4)
    assert abs(after[2]) > SPIN_PROBE_COUNTS / 1024 / PENDULUM.control_period_s - 1.0


@pytest.mark.parametrize("url", SPIN_TWINS)
def test_the_spin_limit_passes_every_twin_over_a_pty(url: str) -> None:
    """README's bring-up twin failed with "no tick reported 2 rev/s ... (fastest -0.6
    rev/s)" on every run: the probe's jump never reached its encoder."""
    item = _spin_over_pty(_served_twin(url))
    assert item.passed, item.figures
    assert item.figures.startswith("SPIN True at"), item.figures
    _assert_the_probes_jump(item)


@pytest.mark.parametrize("url", SPIN_TWINS)
def test_the_spin_limit_fails_a_board_that_ignores_it_on_every_twin(url: str) -> None:
    item = _spin_over_pty(_served_twin(url, spin_limit_rev_s=1e3))
    assert item.passed is False
    assert item.figures.startswith("SPIN False at"), item.figures
    _assert_the_probes_jump(item)


def test_the_spin_limit_passes_the_readmes_twin_in_real_time() -> None:
    """As the README serves it: ``sim-device --serial`` without ``--lockstep``."""
    server, where = open_calibrating_server("pendulum", README_TWIN, serial_path="pty")
    with ServerThread(server):
        device = make_device(PENDULUM, f"serial://{where}?timeout=2&servo_stop_ms=0")
        try:
            device.reset(seed=0)
            item = check_spin(device, PENDULUM)  # type: ignore[arg-type]
        finally:
            device.close()
    assert item.passed, item.figures
    assert item.figures.startswith("SPIN True at"), item.figures


@pytest.mark.broker
def test_the_watchdog_trips_on_a_real_time_device(mosquitto: Mosquitto) -> None:
    server, _ = open_calibrating_server("pendulum", "twin", mqtt_url=mosquitto.url("pend"))
    with ServerThread(server):
        url = mosquitto.url("pend", query="timeout=2&servo_stop_ms=300")
        result = CliRunner().invoke(main, ["check", "pendulum", "--device", url])
    lines = result.output.splitlines()
    watchdog = next(line for line in lines if "watchdog" in line)
    assert watchdog.startswith("PASS") and "WATCHDOG True" in watchdog, result.output
    # SPIN lasts one 25 ms stream tick here, which the check must catch between its steps
    spin = next(line for line in lines if "spin limit" in line)
    assert spin.startswith("PASS") and "SPIN True" in spin, result.output
    # The servo step's figures on a real-time device follow the host's load (a CI run with
    # both cores busy training measured a steady error of 0.020 rad against the 0.02
    # limit); the lockstep cases above assert them, and that nothing else fails.


class LateTickServer(DeviceServer):
    """A real-time served twin on a busy host. For the first ``late`` spin probes, as the
    probe's record write came in, the server had been descheduled for 0.2 s just as a
    stream tick fell due: on waking it runs that overdue tick (and skips ahead rather than
    burst, as it does) before it reads the write. The next tick then sees the probe's
    300-count jump over 0.225 s, 1.3 rev/s: under the limit, and rightly without SPIN."""

    def __init__(self, *args: object, late: int = 1, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.late = late
        self.writes = 0

    def handle(self, data: bytes) -> None:
        if len(data) > 2 and data[2] == MessageId.WRITE_CALIBRATION:
            self.writes += 1  # a probe writes the shifted record, then restores it
            if self.writes % 2 == 1 and self.writes // 2 < self.late:
                time.sleep(0.2)
                self._tick()
        super().handle(data)


def _spin_item(mosquitto: Mosquitto, late: int, spin_limit_rev_s: float = 2.0) -> CheckItem:
    config = PendulumMcuConfig(spin_limit_rev_s=spin_limit_rev_s)
    twin = make_twin(PENDULUM, "twin", False, mcu_config=config)  # a 1024-count encoder
    transport = MqttTransport(MqttAddress.parse(mosquitto.url("pend")), "device")
    with ServerThread(LateTickServer(twin, transport, late=late)):
        device = make_device(PENDULUM, mosquitto.url("pend", query="timeout=2&servo_stop_ms=0"))
        try:
            device.reset(seed=0)
            return check_spin(device, PENDULUM)  # type: ignore[arg-type]
        finally:
            device.close()


@pytest.mark.broker
def test_the_spin_limit_passes_a_real_time_twin_whose_tick_came_late(
    mosquitto: Mosquitto,
) -> None:
    """One probe was all: a late tick made it "SPIN False on a 300-count encoder jump"."""
    item = _spin_item(mosquitto, late=1)
    assert item.passed, item.figures
    assert item.figures.startswith("SPIN True at") and f"probe 2 of {SPIN_PROBES}" in item.figures


@pytest.mark.broker
def test_the_spin_limit_still_fails_a_board_that_ignores_it_in_real_time(
    mosquitto: Mosquitto,
) -> None:
    """The reported speed is past the limit and SPIN is not raised: late tick or not."""
    item = _spin_item(mosquitto, late=1, spin_limit_rev_s=1e3)
    assert item.passed is False
    # the speed the board derives depends on when its ticks came (real time): past the limit
    pattern = r"SPIN False at (-?[\d.]+) rev/s reported on .*\(limit 2 rev/s\)"
    reported = re.fullmatch(pattern, item.figures)
    assert reported is not None and abs(float(reported[1])) > 2.0, item.figures


@pytest.mark.slow
@pytest.mark.broker
def test_the_spin_limit_fails_when_no_probe_shows_the_limit_crossed(mosquitto: Mosquitto):
    """Every probe came late: nothing proves the limit works, and the item says why."""
    item = _spin_item(mosquitto, late=SPIN_PROBES)
    assert item.passed is False
    assert f"no tick reported 2 rev/s on a 300-count encoder jump in {SPIN_PROBES} probes" in (
        item.figures
    ), item.figures


def test_the_histogram_counts_every_sample() -> None:
    samples = [1.0, 1.1, 1.2, 5.0, 9.5]
    lines = latency_histogram(samples, bins=4)
    assert sum(int(line.rsplit("|", 1)[1]) for line in lines[:-1]) == len(samples)
    assert "max 9.50 ms" in lines[-1]


def test_step_response_tells_a_healthy_servo_from_a_half_strength_one_after_any_reset() -> None:
    """A reset leaves the pendulum swinging; its reaction on the soft arm servo must not
    fail a healthy servo or pass a half-strength one, whatever the reset drew (a 1 s
    settle failed a healthy servo in 1 check of 30)."""
    rest = np.zeros(1, np.float32)
    for strength, healthy in ((1.0, True), (0.5, False)):
        twin = make_twin(PENDULUM, "twin", False, realism=TwinRealism(servo_strength=(strength,)))
        verdicts = []
        for seed in range(40):
            twin.reset(seed=seed)
            verdicts.append(step_response(twin, PENDULUM, 0, rest).passed)
        assert verdicts == [healthy] * 40, (strength, verdicts)
