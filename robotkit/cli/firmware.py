"""``robotkit flash``: build and upload the firmware, then provision the board over serial.

Uploading needs PlatformIO (``pio``); provisioning speaks the firmware's console
(``firmware/lib/robotkit/src/robotkit/console.h``): one ``set KEY VALUE`` line per setting,
then ``save`` (the board writes NVS) and ``reboot``. Credentials go from the command line
(or a hidden prompt, or the environment) straight to the board: they are never written to a
file, and the board never echoes a password back.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol
from urllib.parse import urlsplit

import click

ROBOTS = ("pendulum", "quadruped")
DEFAULT_MQTT_PORT = 1883
REPLY_TIMEOUT_S = 3.0
"""How long the console may take to answer one line."""


class ProvisioningError(RuntimeError):
    """The board refused a setting or did not answer."""


@dataclass(frozen=True)
class Provisioning:
    """What ``robotkit flash`` writes into the board's NVS."""

    wifi_ssid: str
    """The WiFi network's name (at most 32 bytes)."""
    wifi_password: str
    """WPA2 passphrase (8 to 63 characters), empty for an open network."""
    broker_host: str
    """MQTT broker host name or IPv4 address."""
    broker_port: int
    """MQTT broker port."""
    robot_id: str
    """The board's id: its topics are robotkit/<robot-id>/..."""
    mqtt_user: str = ""
    """MQTT user name, if the broker wants one."""
    mqtt_password: str = ""
    """MQTT password, if the broker wants one."""

    def lines(self) -> list[tuple[str, str]]:
        """(console line, how to name it in messages): secrets never appear in the second."""
        lines = [
            (f"set wifi_ssid {self.wifi_ssid}", "wifi_ssid"),
            (f"set wifi_password {self.wifi_password}", "wifi_password"),
            (f"set broker {self.broker_host}:{self.broker_port}", "broker"),
            (f"set mqtt_user {self.mqtt_user}", "mqtt_user"),
            (f"set mqtt_password {self.mqtt_password}", "mqtt_password"),
            (f"set robot_id {self.robot_id}", "robot_id"),
            ("save", "save"),
        ]
        return lines


def parse_broker(text: str) -> tuple[str, int, str, str]:
    """``host``, ``host:port`` or ``mqtt://[user:password@]host[:port][/...]`` to
    (host, port, user, password)."""
    url = urlsplit(text if "://" in text else f"mqtt://{text}")
    if url.scheme not in ("mqtt", "tcp") or not url.hostname:
        raise ValueError(f"broker must be host[:port] or mqtt://host[:port], got {text!r}")
    try:
        port = url.port or DEFAULT_MQTT_PORT
    except ValueError as error:
        raise ValueError(f"bad broker port in {text!r}") from error
    return url.hostname, port, url.username or "", url.password or ""


class LineLink(Protocol):
    """A text line link to the board's console (a serial port; a pipe in tests)."""

    def write_line(self, line: str) -> None: ...

    def read_line(self, timeout_s: float) -> str | None: ...


def missing_port(port: str) -> str | None:
    """One line when ``port`` names a device file that does not exist, else None (a port
    that is not a path, such as Windows' ``COM3``, is left to pyserial)."""
    if not port.startswith("/") or Path(port).exists():
        return None
    return (
        f"no serial port {port} (is the board plugged in? "
        "python -m serial.tools.list_ports lists the ports there are)"
    )


class SerialLineLink:
    """The console over a pyserial port."""

    def __init__(self, port: str, open_timeout_s: float = 15.0) -> None:
        """``open_timeout_s``: how long to wait for the port to appear and open (after an
        upload the S2's USB port re-enumerates); 0 tries once."""
        import serial  # pyserial; imported here so ``robotkit --help`` stays light

        deadline = time.monotonic() + open_timeout_s
        while True:
            try:
                self._serial = serial.Serial(port, 115200, timeout=0.1)
                break
            except serial.SerialException as error:
                if time.monotonic() >= deadline:
                    reason = missing_port(port) or f"cannot open {port}: {error}"
                    raise ProvisioningError(reason) from None
                time.sleep(0.5)
        self._buffer = b""

    def write_line(self, line: str) -> None:
        self._serial.write(line.encode("utf-8") + b"\n")
        self._serial.flush()

    def read_line(self, timeout_s: float) -> str | None:
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buffer:
            if time.monotonic() > deadline:
                return None
            self._buffer += self._serial.read(256)
        line, _, self._buffer = self._buffer.partition(b"\n")
        return line.decode("utf-8", "replace").strip()

    def close(self) -> None:
        self._serial.close()


def _answer(link: LineLink, timeout_s: float) -> str:
    """The next console reply (OK/ERR), skipping the boot banner and other output."""
    deadline = time.monotonic() + timeout_s
    while True:
        line = link.read_line(max(0.0, deadline - time.monotonic()))
        if line is None:
            raise ProvisioningError("the board did not answer (is it running robotkit firmware?)")
        if line.startswith(("OK", "ERR")):
            return line


def provision(link: LineLink, settings: Provisioning, reboot: bool = True) -> None:
    """Write the settings through the console; raises ProvisioningError on a refusal."""
    link.write_line("")  # ends any half-typed line
    link.write_line("version")
    _answer(link, REPLY_TIMEOUT_S * 3)  # the first answer may wait for the boot banner
    for line, name in settings.lines():
        reply = _answer_to(link, line)
        if reply.startswith("ERR"):
            raise ProvisioningError(f"the board refused {name}: {reply[4:]}")
    if reboot:
        link.write_line("reboot")


def _answer_to(link: LineLink, line: str) -> str:
    link.write_line(line)
    return _answer(link, REPLY_TIMEOUT_S)


NO_PLATFORMIO = (
    "PlatformIO (pio) is not installed: pip install 'robotkit[flash]' (PlatformIO and "
    "esptool), or pass --no-upload to only provision a board that is already flashed"
)


def find_pio() -> str | None:
    """The PlatformIO command on PATH, if any."""
    return shutil.which("pio") or shutil.which("platformio")


def upload_command(pio: str, robot: str, port: str, project_dir: Path) -> list[str]:
    """``pio run -d PROJECT -e ROBOT -t upload --upload-port PORT``."""
    return [pio, "run", "-d", str(project_dir), "-e", robot, "-t", "upload", "--upload-port", port]


def upload(robot: str, port: str, project_dir: Path) -> None:
    """``pio run -e ROBOT -t upload`` for the board on ``port``."""
    pio = find_pio()
    if pio is None:
        raise click.ClickException(NO_PLATFORMIO)
    if not (project_dir / "platformio.ini").exists():
        raise click.ClickException(f"no platformio.ini in {project_dir} (use --project-dir)")
    result = subprocess.run(upload_command(pio, robot, port, project_dir), check=False)
    if result.returncode != 0:
        raise click.ClickException(f"pio run failed with status {result.returncode}")


def default_project_dir(copy: bool = True) -> Path:
    """The firmware project to build: a source checkout's ``firmware/`` in place; the one a
    wheel ships, copied first into a writable cache folder per robotkit version (PlatformIO
    writes its ``.pio`` build folder into the project, and site-packages may be read-only).
    ``copy=False`` only names that folder (``--dry-run``)."""
    from robotkit import __version__
    from robotkit.paths import firmware_dir, is_installed_copy

    try:
        shipped = firmware_dir()
    except FileNotFoundError as error:
        raise click.ClickException(str(error)) from None
    if not is_installed_copy(shipped):
        return shipped
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    build_copy = cache / "robotkit" / f"firmware-{__version__}"
    if copy:
        shutil.copytree(shipped, build_copy, dirs_exist_ok=True)  # keeps .pio between flashes
    return build_copy


NO_TERMINAL_FOR_PASSWORD = (
    "no terminal to ask for the WiFi password: pass --wifi-password PASS or set "
    "ROBOTKIT_WIFI_PASSWORD (--wifi-password '' for an open network)"
)


def print_dry_run(
    robot: str,
    port: str,
    settings: Provisioning,
    no_upload: bool,
    project_dir: Path | None,
    password_asked: bool = False,
) -> None:
    """Print what ``robotkit flash`` would do, running nothing and opening no port."""
    click.echo("dry run: nothing is built, uploaded or written to the board")
    if no_upload:
        click.echo("upload: skipped (--no-upload)")
    else:
        directory = project_dir or default_project_dir(copy=False)
        pio = find_pio()
        click.echo(f"PlatformIO project: {directory}")
        if project_dir is None:
            from robotkit.paths import firmware_dir

            shipped = firmware_dir()
            if shipped != directory:
                click.echo(f"  copied first from {shipped}")
        click.echo(f"PlatformIO environment: {robot} (platformio.ini [env:{robot}])")
        for name in ("platformio.ini", "src", "lib"):
            click.echo(f"  builds from {directory / name}")
        command = upload_command(pio or "pio", robot, port, directory)
        click.echo(f"would run: {shlex.join(command)}")
        if pio is None:
            click.echo(f"  but: {NO_PLATFORMIO}")
    click.echo(f"then provision over the console on {port}")
    problem = missing_port(port)
    if problem is not None:
        click.echo(f"  but: {problem}")
    for line, name in settings.lines():
        shown = line
        if name in ("wifi_password", "mqtt_password"):
            secret = settings.wifi_password if name == "wifi_password" else settings.mqtt_password
            shown = f"set {name} " + ("(set)" if secret else "(empty)")
            if name == "wifi_password" and password_asked:
                shown = f"set {name} (asked for on the terminal)"
        click.echo(f"  {shown}")
    click.echo("  reboot")


@click.command()
@click.argument("robot", type=click.Choice(ROBOTS))
@click.option("--port", required=True, help="The board's serial port, e.g. /dev/ttyACM0.")
@click.option("--wifi-ssid", required=True, help="WiFi network name.")
@click.option(
    "--wifi-password",
    envvar="ROBOTKIT_WIFI_PASSWORD",
    default=None,
    help="WiFi passphrase; asked for (hidden) on a terminal when not given, an error "
    "without one. Env: ROBOTKIT_WIFI_PASSWORD.",
)
@click.option("--broker", required=True, help="MQTT broker: host[:port] or mqtt://host[:port].")
@click.option("--robot-id", required=True, help="The board's id (topics robotkit/<id>/...).")
@click.option("--mqtt-user", default="", help="MQTT user name, if the broker needs one.")
@click.option(
    "--mqtt-password",
    envvar="ROBOTKIT_MQTT_PASSWORD",
    default="",
    help="MQTT password. Env: ROBOTKIT_MQTT_PASSWORD.",
)
@click.option("--no-upload", is_flag=True, help="Only provision a board already flashed.")
@click.option(
    "--project-dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="The PlatformIO project [the one robotkit ships: firmware/ of a checkout, or the "
    "wheel's copy, built in ~/.cache/robotkit].",
)
@click.option(
    "--dry-run",
    is_flag=True,
    help="Print the PlatformIO command, project, environment and the settings to provision "
    "(passwords hidden), and run nothing.",
)
def flash(
    robot: str,
    port: str,
    wifi_ssid: str,
    wifi_password: str | None,
    broker: str,
    robot_id: str,
    mqtt_user: str,
    mqtt_password: str,
    no_upload: bool,
    project_dir: Path | None,
    dry_run: bool,
) -> None:
    """Flash ROBOT's firmware onto the board at --port and provision WiFi, broker and id."""
    try:
        host, broker_port, url_user, url_password = parse_broker(broker)
    except ValueError as error:
        raise click.ClickException(str(error)) from None
    problem = missing_port(port)
    if problem is not None and not dry_run:  # before a prompt, a build of minutes, 15 s of retries
        raise click.ClickException(problem)
    if wifi_password is None and not dry_run:
        if not sys.stdin.isatty():
            raise click.ClickException(NO_TERMINAL_FOR_PASSWORD)
        wifi_password = click.prompt(
            "WiFi password (empty for an open network)",
            default="",
            hide_input=True,
            show_default=False,
        )
    settings = Provisioning(
        wifi_ssid=wifi_ssid,
        wifi_password=wifi_password or "",
        broker_host=host,
        broker_port=broker_port,
        robot_id=robot_id,
        mqtt_user=mqtt_user or url_user,
        mqtt_password=mqtt_password or url_password or os.environ.get("ROBOTKIT_MQTT_PASSWORD", ""),
    )
    if dry_run:
        print_dry_run(robot, port, settings, no_upload, project_dir, wifi_password is None)
        return
    if not no_upload:
        upload(robot, port, project_dir or default_project_dir())
    link = None
    try:
        # after an upload the S2's USB port re-enumerates: wait for it; else try once
        link = SerialLineLink(port, open_timeout_s=0.0 if no_upload else 15.0)
        provision(link, settings)
    except ProvisioningError as error:
        raise click.ClickException(str(error)) from None
    finally:
        if link is not None:
            link.close()
    click.echo(f"{robot} board on {port} provisioned as {robot_id}, broker {host}:{broker_port}")
