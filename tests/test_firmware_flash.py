"""``robotkit flash``: provisioning against the firmware's own console code, and the CLI's
one-line errors. The console runs as a host program built from firmware/lib."""

from __future__ import annotations

import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from _firmware import build_host_program
from click.testing import CliRunner

from robotkit.cli import main
from robotkit.cli.firmware import Provisioning, ProvisioningError, parse_broker, provision


class PipeLink:
    """A LineLink to a console program's stdin/stdout."""

    def __init__(self, process: subprocess.Popen[str]) -> None:
        self.process = process
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.put(line.strip())

    def write_line(self, line: str) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()

    def read_line(self, timeout_s: float) -> str | None:
        try:
            return self.lines.get(timeout=timeout_s)
        except queue.Empty:
            return None


@pytest.fixture
def console() -> Iterator[PipeLink]:
    if shutil.which("g++") is None or shutil.which("make") is None:
        pytest.skip("g++ or make is not installed")
    process = subprocess.Popen(
        [str(build_host_program("console-host", "console_host"))],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield PipeLink(process)
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(timeout=10)
        for stream in (process.stdin, process.stdout, process.stderr):
            if stream is not None:
                stream.close()


SETTINGS = Provisioning(
    wifi_ssid="Lab Net 5",
    wifi_password="correct horse battery",
    broker_host="192.168.1.20",
    broker_port=1884,
    robot_id="pendulum-01",
    mqtt_user="kit",
    mqtt_password="s3cret pass",
)


def test_provisioning_writes_every_setting_through_the_real_console(console: PipeLink) -> None:
    provision(console, SETTINGS)
    assert console.process.wait(timeout=10) == 0  # the console rebooted
    assert console.process.stderr is not None
    saved = console.process.stderr.read()
    assert (
        "NVS wifi_ssid=Lab Net 5|wifi_password=correct horse battery|broker=192.168.1.20:1884|"
        "mqtt_user=kit|mqtt_password=s3cret pass|robot_id=pendulum-01"
    ) in saved


def test_a_refused_setting_names_the_setting_not_the_secret(console: PipeLink) -> None:
    bad = Provisioning("Lab", "short", "broker.local", 1883, "pendulum-01")
    with pytest.raises(ProvisioningError, match="wifi_password") as error:
        provision(console, bad)
    assert "short" not in str(error.value)
    bad_id = Provisioning("Lab", "", "broker.local", 1883, "pendulum/01")
    with pytest.raises(ProvisioningError, match="robot_id"):
        provision(console, bad_id)


def test_a_silent_port_is_a_clear_error() -> None:
    class Silent:
        def write_line(self, line: str) -> None:
            pass

        def read_line(self, timeout_s: float) -> str | None:
            return None

    with pytest.raises(ProvisioningError, match="did not answer"):
        provision(Silent(), SETTINGS)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("broker.local", ("broker.local", 1883, "", "")),
        ("10.0.0.2:1884", ("10.0.0.2", 1884, "", "")),
        ("mqtt://kit:pw@host:1885/pendulum-01", ("host", 1885, "kit", "pw")),
    ],
)
def test_broker_forms(text: str, expected: tuple[str, int, str, str]) -> None:
    assert parse_broker(text) == expected


def test_bad_broker_is_refused() -> None:
    with pytest.raises(ValueError, match="broker"):
        parse_broker("http://host")


def test_flash_without_platformio_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", "/nonexistent")
    result = CliRunner().invoke(
        main,
        [
            "flash",
            "pendulum",
            "--port",
            "/dev/null",
            "--wifi-ssid",
            "Lab",
            "--wifi-password",
            "correct horse",
            "--broker",
            "broker.local",
            "--robot-id",
            "pendulum-01",
        ],
    )
    assert result.exit_code != 0
    assert "PlatformIO (pio) is not installed: pip install 'robotkit[flash]'" in result.output
    assert "Traceback" not in result.output
    assert "correct horse" not in result.output


FLASH = [
    "flash",
    "pendulum",
    "--wifi-ssid",
    "Lab",
    "--broker",
    "mqtt://kit:mqtt-secret@broker.local:1884",
    "--robot-id",
    "pendulum-01",
]


def test_no_terminal_for_the_password_is_one_line_naming_the_option() -> None:
    """stdin is /dev/null (a script, CI, a pipe): no prompt that reads nothing and aborts."""
    environment = {k: v for k, v in os.environ.items() if k != "ROBOTKIT_WIFI_PASSWORD"}
    result = subprocess.run(
        [sys.executable, "-m", "robotkit", *FLASH, "--port", "/dev/null", "--no-upload"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
        env=environment,
    )
    assert result.returncode == 1
    assert result.stdout == ""
    assert result.stderr.strip().splitlines() == [
        "Error: no terminal to ask for the WiFi password: pass --wifi-password PASS or set "
        "ROBOTKIT_WIFI_PASSWORD (--wifi-password '' for an open network)"
    ]


def test_no_upload_to_a_missing_port_fails_at_once() -> None:
    started = time.monotonic()
    result = CliRunner().invoke(
        main, [*FLASH, "--wifi-password", "correct horse", "--port", "/dev/ttyNOPE", "--no-upload"]
    )
    assert time.monotonic() - started < 2.0  # it waited 15 s for the port before
    assert result.exit_code == 1
    assert result.output.strip().splitlines() == [
        "Error: no serial port /dev/ttyNOPE (is the board plugged in? "
        "python -m serial.tools.list_ports lists the ports there are)"
    ]


def test_dry_run_prints_the_command_and_settings_and_runs_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A PlatformIO on PATH that would leave a mark if it ran; a real pty as the port."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    ran = tmp_path / "pio-ran"
    pio = bin_dir / "pio"
    pio.write_text(f"#!/bin/sh\ntouch {ran}\n")
    pio.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    master, slave = os.openpty()
    try:
        port = os.ttyname(slave)
        result = CliRunner().invoke(
            main, [*FLASH, "--wifi-password", "correct horse", "--port", port, "--dry-run"]
        )
    finally:
        os.close(master)
        os.close(slave)
    assert result.exit_code == 0, result.output
    from robotkit.paths import firmware_dir

    project = firmware_dir()
    assert f"would run: {pio} run -d {project} -e pendulum -t upload --upload-port {port}" in (
        result.output
    )
    assert "PlatformIO environment: pendulum" in result.output
    assert f"builds from {project / 'platformio.ini'}" in result.output
    for line in ("set wifi_ssid Lab", "set broker broker.local:1884", "set mqtt_user kit",
                 "set wifi_password (set)", "set mqtt_password (set)",
                 "set robot_id pendulum-01", "save", "reboot"):  # fmt: skip
        assert f"  {line}\n" in result.output
    assert "correct horse" not in result.output
    assert "mqtt-secret" not in result.output
    assert not ran.exists()


def test_dry_run_needs_no_password_and_names_what_is_missing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("ROBOTKIT_WIFI_PASSWORD", raising=False)
    result = CliRunner().invoke(main, [*FLASH, "--port", "/dev/ttyNOPE", "--dry-run"])
    assert result.exit_code == 0, result.output
    assert "set wifi_password (asked for on the terminal)" in result.output
    assert "but: PlatformIO (pio) is not installed: pip install 'robotkit[flash]'" in (
        result.output
    )
    assert "but: no serial port /dev/ttyNOPE" in result.output
