"""``robotkit identify`` against ``robotkit sim-device`` serving twins with non-default
realism (set by URL query or by a realism file), and the realism files it writes.

Each served twin is seeded (``--seed 1``), so a run draws the same noise and latencies
every time; the tolerances are still what the method can promise, each with its reason.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from broker import Mosquitto
from click.testing import CliRunner
from test_calibrate import _sim_device

from robotkit.bringup.served import open_calibrating_server
from robotkit.cli import main
from robotkit.devices import make_device
from robotkit.devices.base import DeviceError
from robotkit.devices.server import ServerThread
from robotkit.devices.twin.realism import TwinRealism, load_realism_file, realism_file_text
from robotkit.robots import get_robot

PENDULUM = {
    "action_latency_s": 0.018,
    "action_jitter_s": 0.008,
    "observation_delay_s": 0.005,
    "encoder_noise_counts": 1.0,
    "arm_noise_counts": 1.0,
    "servo_stiffness": (0.8,),
    "servo_damping": (1.25,),
    "servo_torque": (0.85,),
    "pendulum_damping": 1.6,
}
"""Every figure identify measures, away from the default (10 ± 5 ms, 0 ms, 0.5 and 2
counts, the model's servo and pendulum)."""
QUADRUPED = {
    "action_latency_s": 0.018,
    "action_jitter_s": 0.008,
    "observation_delay_s": 0.005,
    "arm_noise_counts": 4.0,
    "imu_noise_rad": 0.01,
    "servo_stiffness": (0.8,) * 8,
    "servo_damping": (1.25,) * 8,
    "servo_torque": (0.85,) * 8,
}

DELAY_TOLERANCE_S = 1e-6
"""In lockstep the stamps put each reading on the physics step's grid: the delay is exact."""
LATENCY_TOLERANCE_S = {"pendulum": 0.003, "quadruped": 0.006}
"""The mean of 18 (pendulum) or 15 (quadruped) steps' latencies: the draws (uniform ±8 ms,
rounded to 5 ms physics steps: 5 ms spread) give it to ±1.2 ms (1σ) on their own. The
quadruped's replay also starts from its own stand, not the robot's (the feet settle a
little differently), which shifts its latencies by up to 5 ms."""
JITTER_TOLERANCE = 0.6
"""Relative. The spread of 15-18 draws is known to about ±18 % (1σ), the rounding to
physics steps widens a ±8 ms jitter to an equivalent ±8.6 ms, and the sensor noise's share
of the spread is estimated, not known."""
NOISE_TOLERANCE = {
    "encoder_noise_counts": 0.25,
    "arm_noise_counts": 0.25,
    "imu_noise_rad": 0.2,
}
"""Relative. 250 readings (pendulum, 15 s still) give a noise figure to 8 % (1σ, 2nd
differences); the quadruped pools 8 servo channels (3 %) and pitch and roll (5 %)."""
QUADRUPED_FEEDBACK_TOLERANCE = 0.1
SERVO_TOLERANCE = {
    "pendulum": {"servo_stiffness": 0.1, "servo_damping": 0.1, "servo_torque": 0.1},
    "quadruped": {"servo_stiffness": 0.1, "servo_damping": 0.15, "servo_torque": 0.2},
}
"""Relative. The pendulum's arm is fitted to 10 % against its noise and latency jitter. The
quadruped's 8 servos share one fit while the body and feet load each differently, and its
torque limit shows only in the first period of its largest steps: 20 %."""
PENDULUM_DAMPING_TOLERANCE = 0.1
"""Relative: the free swing's decay rate is fitted to a few % by the damped sinusoid; the
arm's coupling (fitted servo) carries the rest."""
HELD_OUT_GAIN = 0.5
"""The fitted twin must follow the held-out chirp at most half as far off as the default."""

CASES = [
    ("pendulum", "mqtt", "url"),
    ("pendulum", "pty", "file"),
    ("quadruped", "mqtt", "file"),
    ("quadruped", "pty", "url"),
]


def _query(figures: dict[str, object]) -> str:
    def text(value: object) -> str:
        return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)

    return "&".join(f"{key}={text(value)}" for key, value in figures.items())


def _twin_url(robot: str, how: str, folder: Path) -> str:
    figures = PENDULUM if robot == "pendulum" else QUADRUPED
    if how == "url":
        return "twin?" + _query(figures)
    realism = TwinRealism().with_changes(**figures)
    path = folder / f"served-{robot}.toml"
    path.write_text(realism_file_text(robot, realism, tuple(figures), {}))
    return f"twin://{path}"


def _identify(*args: str) -> object:
    """``robotkit identify``, retried while the served twin is still starting up."""
    deadline = time.monotonic() + 30
    while True:
        result = CliRunner().invoke(main, ["identify", *args])
        if "no answer to PING" not in result.output or time.monotonic() > deadline:
            return result
        time.sleep(0.3)


def _relative(found: float, wanted: float) -> float:
    return abs(found - wanted) / wanted


@pytest.mark.broker
@pytest.mark.parametrize(("robot", "transport", "how"), CASES)
def test_identify_recovers_the_served_twins_figures(
    robot: str, transport: str, how: str, mosquitto: Mosquitto, tmp_path: Path
) -> None:
    twin_url = _twin_url(robot, how, tmp_path)
    injected = make_device(get_robot(robot), twin_url).realism  # type: ignore[attr-defined]
    output = tmp_path / "my-robot.toml"
    with _sim_device(robot, transport, twin_url, mosquitto, "--lockstep") as (url, _):
        result = _identify(robot, "--device", url, "-o", str(output), "--seed", "1")
    text = result.output  # type: ignore[attr-defined]
    assert result.exit_code == 0, text  # type: ignore[attr-defined]
    assert "fitting the servo" in text and "held_out_rms_rad" in text, text
    found = load_realism_file(output, robot)
    twin = make_device(get_robot(robot), f"twin://{output}")
    try:  # the twin loads what identify wrote
        assert twin.realism == found  # type: ignore[attr-defined]
    finally:
        twin.close()
    _check_timing(robot, found, injected)
    _check_noise(robot, found, injected)
    _check_servo(robot, found, injected)
    fit = _fit_table(output)
    assert fit["held_out_rms_rad"] < HELD_OUT_GAIN * fit["default_twin_rms_rad"], fit


def _check_timing(robot: str, found: TwinRealism, injected: TwinRealism) -> None:
    assert abs(found.observation_delay_s - injected.observation_delay_s) < DELAY_TOLERANCE_S
    latency = found.action_latency_s - injected.action_latency_s
    assert abs(latency) < LATENCY_TOLERANCE_S[robot], (found.action_latency_s, latency)
    jitter = _relative(found.action_jitter_s, injected.action_jitter_s)
    assert jitter < JITTER_TOLERANCE, found.action_jitter_s


def _check_noise(robot: str, found: TwinRealism, injected: TwinRealism) -> None:
    names = ("encoder_noise_counts", "arm_noise_counts")
    if robot == "quadruped":
        names = ("arm_noise_counts", "imu_noise_rad")
    for name in names:
        tolerance = NOISE_TOLERANCE[name]
        if robot == "quadruped" and name == "arm_noise_counts":
            tolerance = QUADRUPED_FEEDBACK_TOLERANCE
        error = _relative(getattr(found, name), getattr(injected, name))
        assert error < tolerance, (name, getattr(found, name))


def _check_servo(robot: str, found: TwinRealism, injected: TwinRealism) -> None:
    for name, tolerance in SERVO_TOLERANCE[robot].items():
        values = np.asarray(getattr(found, name))
        assert len(values) == len(getattr(injected, name))
        error = np.abs(values / np.asarray(getattr(injected, name)) - 1.0)
        assert np.all(error < tolerance), (name, values)
    if robot == "pendulum":
        error = _relative(found.pendulum_damping, injected.pendulum_damping)
        assert error < PENDULUM_DAMPING_TOLERANCE, found.pendulum_damping


def _fit_table(path: Path) -> dict[str, float]:
    import tomllib

    fit = tomllib.loads(path.read_text())["fit"]
    return {k: v for k, v in fit.items() if isinstance(v, float)}


# -- bad input -------------------------------------------------------------------------
def _one_line_error(result: object) -> str:
    output: str = result.output  # type: ignore[attr-defined]
    assert result.exit_code == 1, output  # type: ignore[attr-defined]
    error = output.strip().splitlines()[-1]
    assert error.startswith("Error: ") and output.count("Error") == 1, output
    return error


def test_an_unknown_robot_is_a_usage_error(tmp_path: Path) -> None:
    out = tmp_path / "x.toml"
    result = CliRunner().invoke(main, ["identify", "rover", "--device", "twin", "-o", str(out)])
    assert result.exit_code == 2 and "'rover' is not one of" in result.output, result.output
    assert not out.exists()


def test_an_existing_output_is_kept_without_force(tmp_path: Path) -> None:
    out = tmp_path / "mine.toml"
    out.write_text("# my own notes\n")
    result = CliRunner().invoke(
        main, ["identify", "pendulum", "--device", "mqtt://127.0.0.1:1/x", "-o", str(out)]
    )
    assert "exists: give --force to replace it" in _one_line_error(result)
    assert out.read_text() == "# my own notes\n"


@pytest.mark.broker
def test_a_device_of_the_wrong_robot_is_refused(mosquitto: Mosquitto, tmp_path: Path) -> None:
    server, _ = open_calibrating_server(
        "pendulum", "twin://ideal", mqtt_url=mosquitto.url("pend"), lockstep=True
    )
    out = tmp_path / "quad.toml"
    with ServerThread(server):
        url = mosquitto.url("pend", query="period=0&timeout=5&command_timeout=5")
        result = _identify("quadruped", "--device", url, "-o", str(out))
    assert "is a pendulum, not a quadruped" in _one_line_error(result)
    assert not out.exists()


def _wait_until_served(robot: str, url: str) -> None:
    """The served twin imports MuJoCo and connects before it answers."""
    deadline = time.monotonic() + 30
    while True:
        try:
            make_device(get_robot(robot), url).close()
            return
        except DeviceError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)


@pytest.mark.broker
def test_a_device_that_stops_answering_writes_nothing(mosquitto: Mosquitto, tmp_path: Path) -> None:
    out = tmp_path / "half.toml"
    query = "period=0&timeout=1&command_timeout=1&servo_stop_ms=200"
    with _sim_device(
        "pendulum", "mqtt", "twin", mosquitto, "--lockstep", query=query
    ) as (url, served):  # fmt: skip
        _wait_until_served("pendulum", url)
        identifying = subprocess.Popen(
            [sys.executable, "-m", "robotkit", "identify", "pendulum", "--device", url,
             "-o", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        try:
            assert identifying.stdout is not None
            lines = []
            for line in identifying.stdout:
                lines.append(line)
                if "free swing" in line:  # mid-experiment, the device goes silent
                    os.kill(served.pid, signal.SIGSTOP)
                    break
            output = "".join(lines) + identifying.communicate(timeout=30)[0]
        finally:
            os.kill(served.pid, signal.SIGCONT)
            if identifying.poll() is None:
                identifying.kill()
    assert identifying.returncode == 1, output
    error = output.strip().splitlines()[-1]
    assert error.startswith("Error: ") and "within" in error, output
    assert output.count("Error") == 1, output
    assert not out.exists()
    assert not list(tmp_path.glob(f".{out.name}.*")), "a temporary was left behind"


# -- realism files and twin URLs -------------------------------------------------------
def test_a_realism_file_round_trips_and_takes_a_query(tmp_path: Path) -> None:
    realism = TwinRealism().with_changes(**PENDULUM)
    path = tmp_path / "unit.toml"
    tables = {"fit": {"held_out_rms_rad": 0.01, "held_out": "a chirp"}}
    path.write_text(realism_file_text("pendulum", realism, tuple(PENDULUM), tables))
    assert load_realism_file(path, "pendulum") == realism
    spec = get_robot("pendulum")
    cases = [
        (f"twin://{path}", {}, realism),
        ("twin", {"realism": str(path)}, realism),
        (f"twin://{path}?arm_noise_counts=3", {}, realism.with_changes(arm_noise_counts=3.0)),
    ]
    for url, options, expected in cases:
        twin = make_device(spec, url, **options)
        try:
            assert twin.realism == expected  # type: ignore[attr-defined]
            model = twin.plant.model  # type: ignore[attr-defined]
            assert model.actuator_gainprm[0, 0] == pytest.approx(2.0 * 0.8)
            assert model.actuator_forcerange[0, 1] == pytest.approx(0.32 * 0.85)
            assert model.dof_damping[1] == pytest.approx(0.0015 * 1.6)
        finally:
            twin.close()
    with pytest.raises(ValueError, match="give the twin's realism once"):
        make_device(spec, f"twin://{path}", realism=str(path))


BAD_FILES = [
    ("missing", None, "no realism file"),
    ("not toml", "robot = pendulum\n", "cannot read it as TOML"),
    ("unknown key", 'robot = "pendulum"\ncolour = "red"\n', "unknown keys colour"),
    ("unknown field", "[realism]\nwobble = 1.0\n", "unknown realism field 'wobble'"),
    ("wrong type", '[realism]\naction_latency_s = "fast"\n', "must be a number"),
    ("wrong list", "[realism]\nservo_torque = 0.5\n", "must be a list of numbers"),
    ("out of range", "[realism]\naction_latency_s = -0.01\n", "must not be negative"),
    ("bad base", 'base = "office"\n', "base must be one of"),
    ("other robot", 'robot = "quadruped"\n', "describes the quadruped's twin"),
    ("empty", "", "is empty: a realism file names a base preset"),
    ("comments only", "# my robot, to be filled in\n\n", "is empty"),
    ("empty tables", "[realism]\n[randomize]\n", "sets nothing for the twin"),
    ("robot only", 'robot = "pendulum"\n', "sets nothing for the twin"),
    ("truncated", "[realism]\naction_latency_s = ", "cannot read it as TOML"),
]


@pytest.mark.parametrize(("case", "text", "message"), BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_a_bad_realism_file_is_a_clear_error(
    case: str, text: str | None, message: str, tmp_path: Path
) -> None:
    path = tmp_path / "bad.toml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(ValueError, match=message) as raised:
        make_device(get_robot("pendulum"), f"twin://{path}")
    assert str(path) in str(raised.value)


def test_sim_device_names_a_bad_realism_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    result = CliRunner().invoke(
        main, ["sim-device", "pendulum", "--serial", "--twin-url", f"twin://{path}"]
    )
    assert result.exit_code == 1 and f"no realism file {path}" in result.output, result.output


def test_an_empty_realism_file_is_one_line_where_it_is_used(tmp_path: Path) -> None:
    """It loaded silently as the default twin: a rollout ran, a training would have."""
    path = tmp_path / "my-robot.toml"
    path.write_text("")
    for command in (
        ["rollout", "pendulum", "--policy", "random", "--episodes", "1",
         "--device", f"twin://{path}"],
        ["sim-device", "pendulum", "--serial", "--twin-url", f"twin://{path}"],
    ):  # fmt: skip
        result = CliRunner().invoke(main, command)
        assert result.exit_code == 1, result.output
        assert result.output.strip().splitlines() == [
            f"Error: {path} is empty: a realism file names a base preset, [realism] fields or "
            "[randomize] ranges (robotkit identify writes one; sim_models/*/README.md lists "
            "the fields)"
        ], result.output


def test_servo_figures_by_url_scale_the_model() -> None:
    spec = get_robot("quadruped")
    twin = make_device(spec, "twin?servo_stiffness=" + ",".join(["0.5"] * 8))
    try:
        model = twin.plant.model  # type: ignore[attr-defined]
        assert np.allclose(model.actuator_gainprm[:8, 0], 5.0)
    finally:
        twin.close()
    with pytest.raises(ValueError, match="pendulum_damping"):
        make_device(spec, "twin?pendulum_damping=2")
    with pytest.raises(ValueError, match="servo_damping values must be positive"):
        make_device(get_robot("pendulum"), "twin?servo_damping=0")
    assert math.isclose(TwinRealism().pendulum_damping, 1.0)
