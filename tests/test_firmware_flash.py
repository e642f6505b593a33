"""``robotkit flash``: provisioning against the firmware's own console code, and the CLI's
one-line errors. The console runs as a host program built from firmware/lib."""

from __future__ import annotations

import queue
import shutil
import subprocess
import threading
from collections.abc import Iterator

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
    assert "PlatformIO (pio) is not installed" in result.output
    assert "Traceback" not in result.output
    assert "correct horse" not in result.output
