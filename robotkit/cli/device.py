"""``robotkit sim-device`` (the twin served as a board) and ``robotkit calibrate``."""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import click

from robotkit.devices.base import DeviceError
from robotkit.devices.twin.realism import PRESETS
from robotkit.realtime import RealtimeError, realtime
from robotkit.robots import robot_names


@click.command("sim-device")
@click.argument("robot", type=click.Choice(robot_names()))
@click.option("--mqtt", "mqtt_url", metavar="URL", help="Serve on MQTT: mqtt://host:port/robot-id")
@click.option(
    "--serial",
    "serial_path",
    metavar="PATH",
    is_flag=False,
    flag_value="pty",
    default=None,
    help="Serve on a serial line; without PATH, open a pseudo-terminal and print its path.",
)
@click.option("--lockstep", is_flag=True, help="One observation per action (fast tests).")
@click.option(
    "--stream-period",
    type=click.FloatRange(0.002, 1.0),
    default=0.025,
    show_default=True,
    help="Seconds between streamed observations (real-time mode).",
)
@click.option(
    "--twin",
    "twin_preset",
    type=click.Choice(PRESETS),
    default="default",
    show_default=True,
    help="Realism preset: ideal (no noise or latency), hardware (WiFi delays, deadband, "
    "gear play, supply sag), randomized (the default, drawn afresh at every reset).",
)
@click.option("--ideal", is_flag=True, help="Same as --twin ideal.")
@click.option(
    "--twin-url",
    default=None,
    metavar="URL",
    help="A twin URL instead of --twin, with one unit's calibration errors or realism "
    "fields: twin://ideal?calibration_seed=3, twin?servo_strength=0.3. Its firmware applies "
    "the calibration record the host writes.",
)
@click.option(
    "--encoder-offset",
    type=float,
    default=0.0,
    help="Pendulum: simulate an encoder mounted this many counts off (for calibrate).",
)
@click.option(
    "--duration",
    type=click.FloatRange(min=0),
    default=None,
    help="Stop after this many seconds, counted from the start (waiting for a broker "
    "included: one that never answers is an error after them).",
)
@click.option(
    "--priority",
    type=click.IntRange(0, 99),
    default=0,
    help="Linux: serve under SCHED_RR at this priority, as a board's own core would keep its "
    "timer (benches on a busy host). Needs root or an rtprio limit [0: ordinary].",
)
def sim_device(
    robot: str,
    mqtt_url: str | None,
    serial_path: str | None,
    lockstep: bool,
    stream_period: float,
    twin_preset: str,
    ideal: bool,
    twin_url: str | None,
    encoder_offset: float,
    duration: float | None,
    priority: int,
) -> None:
    """Serve ROBOT's twin as a device over MQTT or serial, until Ctrl-C."""
    from robotkit.bringup.served import open_calibrating_server

    if (mqtt_url is None) == (serial_path is None):
        raise click.ClickException("give one of --mqtt URL or --serial [PATH]")
    with _scheduled(priority):  # before the transport starts its threads: they inherit it
        started = time.monotonic()
        if mqtt_url is not None:
            until = "until it answers" if duration is None else f"for up to {duration:g} s"
            click.echo(f"connecting to the broker of {mqtt_url} (retrying {until})", err=True)
        served_url = twin_url or _twin_url("ideal" if ideal else twin_preset)
        try:
            server, where = open_calibrating_server(
                robot,
                served_url,
                mqtt_url=mqtt_url,
                serial_path=serial_path,
                lockstep=lockstep,
                stream_period_s=stream_period,
                encoder_mount_offset_counts=encoder_offset,
                broker_wait_s=duration,
            )
        except (ValueError, OSError, DeviceError) as error:
            message = str(error)
            if duration is not None and "did not answer within" in message:
                message += " (--duration)"
            raise click.ClickException(message) from None

        stopping: list[int] = []

        def stop(signum: int, frame: FrameType | None) -> None:
            if stopping:  # asked twice: the clean stop is stuck, leave now
                os._exit(128 + signum)
            stopping.append(signum)
            server.stop()

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        mode = "lockstep" if lockstep else f"real time, streaming every {stream_period * 1e3:g} ms"
        if serial_path is not None:
            click.echo(f"serial port: {where}")
        click.echo(
            f"serving the {robot} twin {served_url} ({mode}) on {where}; Ctrl-C stops", err=True
        )
        left = None if duration is None else max(0.0, duration - (time.monotonic() - started))
        try:
            stats = server.serve(left)
        finally:
            server.close()
        click.echo(f"stopped: {stats.summary()}", err=True)


@contextlib.contextmanager
def _scheduled(priority: int) -> Iterator[None]:
    """Under ``realtime(priority)`` for the block; a host that refuses it is one line."""
    with contextlib.ExitStack() as scheduling:
        try:
            scheduling.enter_context(realtime(priority))
        except RealtimeError as error:
            raise click.ClickException(str(error)) from None
        yield


def _twin_url(preset: str) -> str:
    return "twin" if preset == "default" else f"twin://{preset}"


@click.command()
@click.argument("robot", type=click.Choice(robot_names()))
@click.option(
    "--device", "device_url", required=True, help="mqtt://host:port/robot-id or serial://"
)
@click.option(
    "--auto",
    "--yes",
    "auto",
    is_flag=True,
    help="No prompts: the board moves itself (pendulum: hangs, sweeps the arm; quadruped: "
    "stands, steps each leg). Without it each stage waits for Enter, and the pendulum's arm "
    "is centred by eye.",
)
@click.option("--show", is_flag=True, help="Only print the device's record and the host file's.")
@click.option(
    "--restore",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write this saved calibration file back to the device (a bare name not in the "
    "working directory is looked for in the calibration folder).",
)
@click.option(
    "--save",
    "--file",
    "save",
    type=click.Path(dir_okay=False),
    default=None,
    help="The host's calibration file  [default: one a board in the user's data folder, "
    "e.g. ~/.local/share/robotkit/calibration/: calibration-ID.json for an MQTT board's "
    "robot id, calibration-ROBOT.json on a serial port; the path is printed].",
)
@click.option(
    "--samples",
    type=click.IntRange(min=10),
    default=100,
    show_default=True,
    help="Pendulum: control periods the encoder zero averages over.",
)
def calibrate(
    robot: str,
    device_url: str,
    auto: bool,
    show: bool,
    restore: str | None,
    save: str | None,
    samples: int,
) -> None:
    """Calibrate ROBOT on the device: measure, write the board's record and a host file.

    Pendulum: encoder zero (hanging reads π), arm ADC centre and scale, servo direction,
    servo trim (guided: by eye). Quadruped: per-servo trims at the standing pose, the IMU's
    level offsets, each servo's direction and range (checked). docs/bring-up.md has the
    details and tolerances.
    """
    from robotkit.calibration import (
        CalibrationError,
        CalibrationRecord,
        default_calibration_file,
        find_calibration_file,
    )

    host_file = str(save) if save else str(default_calibration_file(robot, _board(device_url)))
    try:
        saved = CalibrationRecord.load(find_calibration_file(restore)) if restore else None
        if saved is not None and saved.robot != robot:
            raise CalibrationError(f"{restore} is a {saved.robot} calibration, not a {robot}'s")
    except CalibrationError as error:
        raise click.ClickException(str(error)) from None
    device = _open_board(robot, device_url)
    try:
        _calibrate_on(device, robot, auto, show, saved, host_file, samples)
    except (CalibrationError, DeviceError, ValueError) as error:
        raise click.ClickException(str(error)) from None
    finally:
        device.close()


def _board(device_url: str) -> str | None:
    """The board a device URL names, if it names one: an MQTT URL's robot id."""
    if not device_url.startswith(("mqtt://", "mqtts://")):
        return None
    from robotkit.devices.transports.mqtt import MqttAddress

    try:
        return MqttAddress.parse(device_url).robot_id
    except ValueError:
        return None  # opening the device says what is wrong with it


def _open_board(robot: str, device_url: str, command: str = "calibrate") -> Any:
    """The board at ``device_url``; a one-line error for an in-process twin or none."""
    from robotkit.devices import make_device
    from robotkit.robots import get_robot

    try:
        device = make_device(get_robot(robot), device_url)
    except (ValueError, DeviceError) as error:
        raise click.ClickException(str(error)) from None
    if not hasattr(device, "read_calibration"):
        device.close()
        raise click.ClickException(
            f"{command} talks to a board: give --device mqtt://... or serial://... "
            "(robotkit sim-device serves a twin as one)"
        )
    return device


def _name_older_files(robot: str, host_file: Path) -> None:
    """Where an older robotkit wrote the default file: the working directory (before the
    data folder), or the folder's one file per robot (before one file per board)."""
    from robotkit.calibration import calibration_dir, default_calibration_file

    if host_file.parent != calibration_dir():
        return  # a --file of the user's own
    for older, where in (
        (Path(f"calibration-{robot}.json"), "in the working directory"),
        (default_calibration_file(robot), "in the calibration folder (one file per robot)"),
    ):
        if older != host_file and older.exists():
            click.echo(
                f"{older} {where} is an older calibrate's file: --show --file {older} reads it"
            )


def _calibrate_on(
    device: Any,
    robot: str,
    auto: bool,
    show: bool,
    saved: Any,
    host_file: str,
    samples: int,
) -> None:
    from robotkit.bringup import calibrate as procedures
    from robotkit.calibration import CalibrationError, CalibrationRecord

    record = procedures.read_record(device, robot)
    click.echo(f"on the device: {_format(record)}")
    if show:
        if Path(host_file).exists():
            try:
                click.echo(f"in {host_file}: {_format(CalibrationRecord.load(host_file))}")
            except CalibrationError as error:
                click.echo(f"in {host_file}: unreadable ({error})")
        else:
            click.echo(f"in {host_file}: no such file")
            _name_older_files(robot, Path(host_file))
        return
    if saved is not None:
        stored = procedures.restore(device, saved)
        click.echo(f"restored and read back: {_format(stored)}")
        return
    prompt = None if auto else _ask
    result: Any
    if robot == "pendulum":
        result = procedures.calibrate_pendulum_fully(device, samples, prompt=prompt)
        encoder = result.encoder
        click.echo(
            f"hanging read {encoder.measured_angle_rad:+.4f} rad (steadiness "
            f"{encoder.resultant:.2f}); encoder offset {encoder.old_offset_counts:g} -> "
            f"{encoder.new_offset_counts:.2f} counts"
        )
        low, centre, high = result.sweep.raw_counts
        click.echo(f"arm ADC at commands -0.8 / 0 / +0.8: {low:.1f} / {centre:.1f} / {high:.1f}")
    else:
        result = procedures.calibrate_quadruped(device, prompt=prompt)
        click.echo("standing error (rad): " + _numbers(result.standing_error_rad))
        click.echo("after the trims (rad): " + _numbers(result.residual_rad))
        click.echo("servo gain (1 nominal): " + _numbers(result.gains))
        pitch, roll = result.level_pitch_roll_rad
        click.echo(f"standing level read pitch {pitch:+.4f} rad, roll {roll:+.4f} rad")
    click.echo(f"written and read back: {_format(result.after)}")
    result.after.save(host_file, measured=result.measurements())
    click.echo(f"saved {host_file}")


def _ask(text: str) -> str:
    answer: str = click.prompt(text, default="", show_default=False)
    return answer


def _numbers(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:+.4f}" for v in values)


def _format(record: object) -> str:
    values = getattr(record, "values", {})
    return ", ".join(f"{name}={value:g}" for name, value in values.items())
