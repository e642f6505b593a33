"""A real mosquitto for tests: own config in a temp dir, a free loopback port, stopped by PID
(``robotkit.devices.local_broker``), with logins and TLS where a test asks for them."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from robotkit.devices.local_broker import (
    LocalBroker,
    find_mosquitto,
    free_port,
    write_loopback_config,
)

MOSQUITTO = find_mosquitto()
MOSQUITTO_PASSWD = shutil.which("mosquitto_passwd")

__all__ = ["MOSQUITTO", "MOSQUITTO_PASSWD", "Mosquitto", "free_port"]


class Mosquitto(LocalBroker):
    """One broker process. ``users`` ({name: password}): password file, no anonymous login."""

    def __init__(
        self,
        directory: Path,
        users: dict[str, str] | None = None,
        tls: bool = False,
        tcp_nodelay: bool = True,
    ) -> None:
        """``tls``: the listener speaks TLS with a fresh self-signed certificate for
        127.0.0.1, whose path is :attr:`ca_file`. ``tcp_nodelay=False``: mosquitto's own
        default, Nagle's algorithm on (about 40 ms more per small round trip)."""
        if MOSQUITTO is None:
            raise RuntimeError("mosquitto is not installed (Debian package mosquitto)")
        self.directory = directory
        self.tls = tls
        self.ca_file = directory / "cert.pem"
        lines = _logins(directory, users) + (_tls(directory, self.ca_file) if tls else [])
        super().__init__(*write_loopback_config(directory, lines=lines, tcp_nodelay=tcp_nodelay))

    def start(self, timeout_s: float = 10.0) -> Mosquitto:
        super().start(timeout_s)
        return self

    def url(self, robot_id: str = "pendulum-01", credentials: str = "", query: str = "") -> str:
        auth = f"{credentials}@" if credentials else ""
        scheme = "mqtts" if self.tls else "mqtt"
        return f"{scheme}://{auth}127.0.0.1:{self.port}/{robot_id}" + (f"?{query}" if query else "")


def _logins(directory: Path, users: dict[str, str] | None) -> list[str]:
    """Config lines: a password file of ``users``, or anonymous clients when there are none."""
    if not users:
        return ["allow_anonymous true"]
    if MOSQUITTO_PASSWD is None:
        raise RuntimeError("mosquitto_passwd is not installed")
    password_file = directory / "passwords"
    password_file.touch(mode=0o600)
    for name, password in users.items():
        subprocess.run(
            [MOSQUITTO_PASSWD, "-b", str(password_file), name, password],
            check=True,
            capture_output=True,
        )
    return ["allow_anonymous false", f"password_file {password_file}"]


def _tls(directory: Path, ca_file: Path) -> list[str]:
    """Config lines for a TLS listener with a fresh self-signed certificate for 127.0.0.1."""
    key = directory / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
         "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", str(key), "-out",
         str(ca_file), "-days", "2", "-subj", "/CN=127.0.0.1",
         "-addext", "subjectAltName=IP:127.0.0.1"],
        check=True,
        capture_output=True,
    )  # fmt: skip
    return [f"cafile {ca_file}", f"certfile {ca_file}", f"keyfile {key}"]
