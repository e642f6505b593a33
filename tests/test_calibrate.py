"""``robotkit calibrate`` against ``robotkit sim-device`` serving twins with a unit's errors.

The served twin's firmware applies the calibration record (``DeviceServer``), so a
calibration that recovers the injected errors makes the twin read true again.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from broker import Mosquitto
from click.testing import CliRunner

from robotkit.bringup.calibrate import MEASURE_S
from robotkit.bringup.served import open_calibrating_server
from robotkit.calibration import CalibrationRecord
from robotkit.cli import main
from robotkit.devices import make_device
from robotkit.devices.server import ServerThread
from robotkit.devices.twin.realism import TwinRealism
from robotkit.robots import get_robot
from robotkit.robots.pendulum import ARM_RANGE_RAD
from robotkit.robots.quadruped import QUADRUPED, SERVO_ACTION_RANGE_RAD, SERVO_HOME_RAD

ENCODER_TOLERANCE_COUNTS = 2.0
ARM_CENTRE_TOLERANCE_COUNTS = 5.0
ARM_SCALE_TOLERANCE = 0.005
"""Relative; the servo's friction shortens both ends of the sweep by about 0.1 %."""
TRIM_TOLERANCE_RAD = 0.02
"""Against the horn offsets: the legs also sag under the body, by up to 0.015 rad, and the
trims take that up too (they set the pose standing, as the robot is used)."""
STANDING_TOLERANCE_RAD = 0.01
"""After calibration each joint stands at its home angle within this, in a fresh stand
(the twin perturbs each start by 0.05 rad, and the legs settle a little differently)."""
IMU_POSE_RAD = 0.002
"""The standing pose itself pitches by up to this."""
LEVEL_SAMPLES = 200
"""Observations the test's level check holds for (it averages the second half)."""


def _imu_tolerance(noise_rad: float, *sample_counts: int) -> float:
    """The pose's pitch plus 4 standard deviations of the averaged IMU noise.

    Each level reading is a mean of ``n`` noisy samples (std ``noise / sqrt(n)``); a
    difference of two such means adds their variances. At 4 sigma a correct calibration
    fails about once in 16,000 runs (a fixed 0.004 rad failed CI once at 0.0041).
    """
    sigma = noise_rad * math.sqrt(sum(1.0 / n for n in sample_counts))
    return IMU_POSE_RAD + 4.0 * sigma


LOCKSTEP = "period=0&timeout=5&command_timeout=5"


def _served(robot: str, transport: str, twin_url: str, broker: Mosquitto | None, *extra: str):
    args = [sys.executable, "-m", "robotkit", "sim-device", robot, "--twin-url", twin_url]
    if transport == "mqtt":
        assert broker is not None
        args += ["--mqtt", broker.url(robot)]
    else:
        args += ["--serial"]
    return subprocess.Popen(
        [*args, *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _device_url(process: subprocess.Popen[str], transport: str, broker: Mosquitto | None,
                robot: str, query: str) -> str:  # fmt: skip
    if transport == "mqtt":
        assert broker is not None
        return broker.url(robot, query=query)
    assert process.stdout is not None
    line = process.stdout.readline()
    assert line.startswith("serial port: "), line
    return f"serial://{line.split(': ', 1)[1].strip()}?{query}"


def _stop(process: subprocess.Popen[str]) -> None:
    if process.poll() is None:
        os.kill(process.pid, signal.SIGTERM)
    try:
        process.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        os.kill(process.pid, signal.SIGKILL)
        process.communicate()


@contextmanager
def _sim_device(
    robot: str, transport: str, twin_url: str, broker: Mosquitto | None, *extra: str,
    query: str = LOCKSTEP,
) -> Iterator[tuple[str, subprocess.Popen[str]]]:  # fmt: skip
    process = _served(robot, transport, twin_url, broker, *extra)
    try:
        yield _device_url(process, transport, broker, robot, query), process
    finally:
        _stop(process)


def _calibrate(*args: str, input: str | None = None) -> str:
    deadline = time.monotonic() + 30
    while True:  # the served twin takes a few seconds to import MuJoCo and connect
        result = CliRunner().invoke(main, ["calibrate", *args], input=input)
        if result.exit_code == 0 or "no answer to PING" not in result.output:
            break
        if time.monotonic() > deadline:
            break
        time.sleep(0.3)
    assert result.exit_code == 0, result.output
    return result.output


def _record_on(robot: str, url: str) -> CalibrationRecord:
    device = make_device(get_robot(robot), url)
    try:
        return CalibrationRecord.from_bytes(device.read_calibration(), robot)  # type: ignore[attr-defined]
    finally:
        device.close()


def _injected(robot: str, twin_url: str) -> TwinRealism:
    twin = make_device(get_robot(robot), twin_url)
    try:
        return twin.realism  # type: ignore[attr-defined, no-any-return]
    finally:
        twin.close()


def _rest(device: object, action: np.ndarray, count: int = 40) -> np.ndarray:
    observations = [device.step(action).observation for _ in range(count)]  # type: ignore[attr-defined]
    return np.asarray(observations[count // 2 :], dtype=np.float64).mean(axis=0)


def _check_pendulum(saved: CalibrationRecord, errors: TwinRealism, url: str) -> None:
    values = saved.values
    offset = math.remainder(values["encoder_offset_counts"] - errors.encoder_offset_counts, 1024)
    assert abs(offset) < ENCODER_TOLERANCE_COUNTS
    gain = 4095 / math.pi * errors.arm_adc_gain
    assert values["arm_counts_per_rad"] == pytest.approx(gain, rel=ARM_SCALE_TOLERANCE)
    # auto sets the arm's zero at the servo's centre: the pot's offset plus the horn's
    centre = 2047.5 + errors.arm_adc_offset_counts + gain * sum(errors.servo_offsets_rad)
    assert abs(values["arm_center_counts"] - centre) < ARM_CENTRE_TOLERANCE_COUNTS
    assert values["servo_direction"] == (-1.0 if errors.reversed_servos else 1.0)
    device = make_device(get_robot("pendulum"), url)
    try:  # now it reads as an ideal twin: hanging is π, command 0.5 is 0.5·π/2 to the right
        device.reset(seed=1)
        hanging = _rest(device, np.zeros(1, np.float32), 100)
        assert abs(abs(math.atan2(hanging[1], hanging[0])) - math.pi) < 3 * 2 * math.pi / 1024
        right = _rest(device, np.full(1, 0.5, np.float32))
        assert right[3] == pytest.approx(0.5 * ARM_RANGE_RAD, abs=0.01)
    finally:
        device.close()


def _check_quadruped(saved: CalibrationRecord, errors: TwinRealism, url: str) -> None:
    trims = np.array([saved.values[f"servo_trim_{i}"] for i in range(8)])
    horn = np.asarray(errors.servo_offsets_rad)
    np.testing.assert_allclose(trims * SERVO_ACTION_RANGE_RAD, -horn, atol=TRIM_TOLERANCE_RAD)
    calibration_samples = round(MEASURE_S / QUADRUPED.control_period_s)
    offset_tolerance = _imu_tolerance(errors.imu_noise_rad, calibration_samples)
    assert saved.values["imu_pitch_offset_rad"] == pytest.approx(
        errors.imu_pitch_bias_rad, abs=offset_tolerance
    )
    assert saved.values["imu_roll_offset_rad"] == pytest.approx(
        errors.imu_roll_bias_rad, abs=offset_tolerance
    )
    device = make_device(get_robot("quadruped"), url)
    try:  # standing, it now reads as an ideal twin: joints at home, level
        device.reset(seed=1)
        standing = _rest(device, np.zeros(8, np.float32), LEVEL_SAMPLES)
        np.testing.assert_allclose(standing[:8], SERVO_HOME_RAD, atol=STANDING_TOLERANCE_RAD)
        level_tolerance = _imu_tolerance(
            errors.imu_noise_rad, calibration_samples, LEVEL_SAMPLES // 2
        )
        assert np.all(np.abs(standing[9:11]) < level_tolerance), standing[9:11]
    finally:
        device.close()


CASES = [
    ("pendulum", "mqtt", "twin?calibration_seed=7"),
    ("pendulum", "pty", "twin://ideal?calibration_seed=11&reversed_servos=0"),
    ("quadruped", "mqtt", "twin?calibration_seed=7"),
    ("quadruped", "pty", "twin://ideal?calibration_seed=11"),
]


@pytest.mark.broker
@pytest.mark.parametrize(("robot", "transport", "twin_url"), CASES)
def test_calibrate_recovers_the_units_errors(
    robot: str, transport: str, twin_url: str, mosquitto: Mosquitto, tmp_path: Path
) -> None:
    errors = _injected(robot, twin_url)
    assert errors.calibration_errors(), "the seed must inject errors"
    saved_path = tmp_path / "unit.json"
    with _sim_device(robot, transport, twin_url, mosquitto, "--lockstep") as (url, _):
        output = _calibrate(robot, "--device", url, "--auto", "--save", str(saved_path))
        saved = CalibrationRecord.load(saved_path)
        assert _record_on(robot, url) == saved  # the board holds what the file holds
        assert "written and read back" in output
        if robot == "pendulum":
            _check_pendulum(saved, errors, url)
        else:
            _check_quadruped(saved, errors, url)
        shown = _calibrate(robot, "--device", url, "--show", "--file", str(saved_path))
        assert shown.count(next(iter(saved.values))) == 2  # the device's and the file's


@pytest.mark.broker
def test_guided_pendulum_takes_the_trim_by_eye(mosquitto: Mosquitto, tmp_path: Path) -> None:
    server, _ = open_calibrating_server(
        "pendulum", "twin://ideal", mqtt_url=mosquitto.url("pend"), lockstep=True
    )
    with ServerThread(server):
        url = mosquitto.url("pend", query=LOCKSTEP)
        path = tmp_path / "guided.json"
        output = _calibrate(
            "pendulum", "--device", url, "--save", str(path), input="\n+0.05\n-0.02\n\n"
        )
        assert "points straight ahead" in output
        saved = CalibrationRecord.load(path)
        assert saved.values["servo_trim"] == pytest.approx(0.03, abs=1e-6)
        # the count at the chosen pulse is the centre: command 0 now reads 0 there
        assert saved.values["arm_center_counts"] == pytest.approx(
            2047.5 + 0.03 * 4095 / 2, abs=ARM_CENTRE_TOLERANCE_COUNTS
        )


def _one_line_error(result: object) -> str:
    output: str = result.output  # type: ignore[attr-defined]
    assert result.exit_code == 1, output  # type: ignore[attr-defined]
    lines = output.strip().splitlines()
    assert lines[-1].startswith("Error: ") and output.count("Error") == 1, output
    assert all(line.startswith("on the device: ") for line in lines[:-1]), output
    return lines[-1]


@pytest.fixture
def served_pendulum(mosquitto: Mosquitto) -> Iterator[tuple[str, CalibrationRecord]]:
    """A served pendulum holding a known, non-default record."""
    server, _ = open_calibrating_server(
        "pendulum", "twin://ideal", mqtt_url=mosquitto.url("pend"), lockstep=True
    )
    old = CalibrationRecord.default("pendulum").replace(encoder_offset_counts=123.0)
    server.calibration = old
    with ServerThread(server):
        yield mosquitto.url("pend", query=LOCKSTEP), old


@pytest.mark.broker
def test_a_device_of_the_wrong_robot_is_refused(
    served_pendulum: tuple[str, CalibrationRecord],
) -> None:
    url, old = served_pendulum
    result = CliRunner().invoke(main, ["calibrate", "quadruped", "--device", url, "--auto"])
    assert "is a pendulum, not a quadruped" in _one_line_error(result)
    assert _record_on("pendulum", url) == old


@pytest.mark.broker
def test_corrupt_or_foreign_files_are_refused(
    served_pendulum: tuple[str, CalibrationRecord], tmp_path: Path
) -> None:
    url, old = served_pendulum
    corrupt = tmp_path / "corrupt.json"
    CalibrationRecord.default("pendulum").replace(servo_trim=0.1).save(corrupt)
    corrupt.write_text(corrupt.read_text().replace("0.1", "0.2", 1))
    result = CliRunner().invoke(
        main, ["calibrate", "pendulum", "--device", url, "--restore", str(corrupt)]
    )
    assert "checksum" in _one_line_error(result)
    foreign = tmp_path / "quadruped.json"
    CalibrationRecord.default("quadruped").save(foreign)
    result = CliRunner().invoke(
        main, ["calibrate", "pendulum", "--device", url, "--restore", str(foreign)]
    )
    assert "is a quadruped calibration" in _one_line_error(result)
    truncated = tmp_path / "truncated.json"
    truncated.write_text('{"robot": "pendulum", "values": {')
    result = CliRunner().invoke(
        main, ["calibrate", "pendulum", "--device", url, "--restore", str(truncated)]
    )
    assert f"calibration file {truncated} is cut short: not valid JSON" in _one_line_error(result)
    assert _record_on("pendulum", url) == old
    good = tmp_path / "good.json"
    wanted = old.replace(servo_trim=0.04)
    wanted.save(good)
    _calibrate("pendulum", "--device", url, "--restore", str(good))
    assert _record_on("pendulum", url) == wanted


STEP_TOLERANCE = 0.1
"""After calibration a commanded step moves each joint by as much within 10 % (the legs
carry the body, so a step's travel depends a little on the pose)."""


def _step_travel(device: object, index: int, command: float = 0.2) -> float:
    """Joint ``index``'s travel (rad) when its action steps from 0 to ``command``."""
    rest = np.zeros(8, np.float32)
    step = rest.copy()
    step[index] = command
    before = _rest(device, rest)[index]
    after = _rest(device, step)[index]
    _rest(device, rest, 10)
    return float(after - before)


@pytest.mark.broker
def test_a_reversed_and_uneven_quadruped_calibrates(mosquitto: Mosquitto, tmp_path: Path) -> None:
    """A servo mounted reversed and servos of uneven strength: the record takes each
    servo's direction and gain, and the robot then stands at home and steps the right way."""
    strength = (1.0, 0.6, 1.0, 0.9, 1.0, 0.8, 0.7, 1.0)
    twin_url = "twin://ideal?calibration_seed=11&reversed_servos=3&servo_strength=" + ",".join(
        f"{v:g}" for v in strength
    )
    server, _ = open_calibrating_server(
        "quadruped", twin_url, mqtt_url=mosquitto.url("quad"), lockstep=True
    )
    with ServerThread(server):
        url = mosquitto.url("quad", query=LOCKSTEP)
        device = make_device(get_robot("quadruped"), url)
        try:
            device.reset(seed=1)
            assert _step_travel(device, 3) < -0.1  # before: the knee turns the wrong way
        finally:
            device.close()
        saved_path = tmp_path / "unit.json"
        output = _calibrate("quadruped", "--device", url, "--auto", "--save", str(saved_path))
        assert "written and read back" in output
        saved = CalibrationRecord.load(saved_path)
        assert _record_on("quadruped", url) == saved
        directions = [saved.values[f"servo_direction_{i}"] for i in range(8)]
        assert directions == [1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0]
        gains = np.array([saved.values[f"servo_gain_{i}"] for i in range(8)])
        assert np.all(np.abs(gains - 1.0) < 0.2), gains
        device = make_device(get_robot("quadruped"), url)
        try:  # stands at home, and each servo follows a step the right way, by as much
            device.reset(seed=1)
            standing = _rest(device, np.zeros(8, np.float32), LEVEL_SAMPLES)
            np.testing.assert_allclose(standing[:8], SERVO_HOME_RAD, atol=STANDING_TOLERANCE_RAD)
            for index in (1, 3, 6):  # the weakest, the reversed one, a weak hip
                travel = _step_travel(device, index)
                wanted = 0.2 * SERVO_ACTION_RANGE_RAD[index]
                assert travel == pytest.approx(wanted, rel=STEP_TOLERANCE), (index, travel)
        finally:
            device.close()


@pytest.mark.broker
def test_a_device_that_stops_answering_keeps_its_record(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    query = "timeout=1&command_timeout=1&servo_stop_ms=200"
    with _sim_device(
        "pendulum", "mqtt", "twin://ideal?calibration_seed=5", mosquitto, query=query
    ) as (url, served):
        old = CalibrationRecord.default("pendulum").replace(encoder_offset_counts=77.0)
        old.save(tmp_path / "old.json")
        _calibrate("pendulum", "--device", url, "--restore", str(tmp_path / "old.json"))
        calibrating = subprocess.Popen(
            [sys.executable, "-m", "robotkit", "calibrate", "pendulum", "--device", url,
             "--auto", "--save", str(tmp_path / "new.json")],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        try:
            time.sleep(4.0)  # into the encoder's measurement
            os.kill(served.pid, signal.SIGSTOP)
            output, _ = calibrating.communicate(timeout=30)
        finally:
            os.kill(served.pid, signal.SIGCONT)
            if calibrating.poll() is None:
                calibrating.kill()
        assert calibrating.returncode == 1, output
        error = output.strip().splitlines()[-1]
        assert error.startswith("Error: ") and "within" in error, output
        assert output.count("Error") == 1
        assert not (tmp_path / "new.json").exists()
        assert _record_on("pendulum", url) == old


def test_twin_url_errors_are_one_line() -> None:
    with pytest.raises(ValueError, match="unknown twin URL parameter 'bogus'"):
        make_device(get_robot("pendulum"), "twin?bogus=1")
    with pytest.raises(ValueError, match="no IMU"):
        make_device(get_robot("pendulum"), "twin?imu_pitch_bias_rad=0.1")
    plain = make_device(get_robot("quadruped"), "twin://hardware")
    seeded = make_device(get_robot("quadruped"), "twin://hardware?calibration_seed=2")
    try:  # the query adds the unit's errors to the preset and changes nothing else
        stripped = seeded.realism.with_changes(  # type: ignore[attr-defined]
            **{name: getattr(TwinRealism(), name) for name in seeded.realism.calibration_errors()}  # type: ignore[attr-defined]
        )
        assert stripped == plain.realism  # type: ignore[attr-defined]
        assert not plain.realism.calibration_errors()  # type: ignore[attr-defined]
    finally:
        plain.close()
        seeded.close()


@pytest.mark.broker
def test_the_file_goes_to_the_data_folder_not_the_working_directory(
    served_pendulum: tuple[str, CalibrationRecord],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Without --save the file lands in the user's data folder, its path printed; --show
    reads it there and --restore finds it by its bare name. A checkout stays clean."""
    from robotkit.calibration import calibration_dir

    url, old = served_pendulum
    work = tmp_path / "checkout"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    expected = calibration_dir() / "calibration-pend.json"  # the board's MQTT robot id
    if sys.platform.startswith("linux"):
        assert expected == tmp_path / "data" / "robotkit" / "calibration" / expected.name
    output = _calibrate("pendulum", "--device", url, "--auto")
    assert f"saved {expected}\n" in output
    assert list(work.iterdir()) == []
    saved = CalibrationRecord.load(expected)
    assert _record_on("pendulum", url) == saved != old
    shown = _calibrate("pendulum", "--device", url, "--show")
    assert f"in {expected}: " in shown
    old.save(tmp_path / "data" / "robotkit" / "calibration" / "before.json")
    _calibrate("pendulum", "--device", url, "--restore", "before.json")
    assert _record_on("pendulum", url) == old
    CalibrationRecord.default("pendulum").save(work / "before.json")  # a path given wins
    _calibrate("pendulum", "--device", url, "--restore", "before.json")
    assert _record_on("pendulum", url) == CalibrationRecord.default("pendulum")
    explicit = _calibrate("pendulum", "--device", url, "--auto", "--save", "mine.json")
    assert "saved mine.json\n" in explicit and (work / "mine.json").exists()
    expected.unlink()
    (work / "calibration-pendulum.json").write_text(explicit)  # where calibrate wrote before
    saved.save(calibration_dir() / "calibration-pendulum.json")  # before one file per board
    shown = _calibrate("pendulum", "--device", url, "--show")
    assert f"in {expected}: no such file" in shown
    assert "calibration-pendulum.json in the working directory is an older calibrate's" in shown
    assert "in the calibration folder (one file per robot) is an older calibrate's" in shown
