"""A real mosquitto for tests: own config in a temp dir, a free loopback port, stopped by PID."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

MOSQUITTO = shutil.which("mosquitto") or (
    "/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None
)
MOSQUITTO_PASSWD = shutil.which("mosquitto_passwd")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


class Mosquitto:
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
        self.port = free_port()
        lines = [
            f"listener {self.port} 127.0.0.1",
            *(["set_tcp_nodelay true"] if tcp_nodelay else []),
            "persistence false",
            f"log_dest file {directory / 'mosquitto.log'}",
        ]
        if os.geteuid() == 0:  # as root mosquitto would switch to its own user: no tmp access
            lines.append("user root")
        if users:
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
            lines += ["allow_anonymous false", f"password_file {password_file}"]
        else:
            lines.append("allow_anonymous true")
        self.tls = tls
        self.ca_file = directory / "cert.pem"
        if tls:
            key = directory / "key.pem"
            subprocess.run(
                ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
                 "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", str(key), "-out",
                 str(self.ca_file), "-days", "2", "-subj", "/CN=127.0.0.1",
                 "-addext", "subjectAltName=IP:127.0.0.1"],
                check=True,
                capture_output=True,
            )  # fmt: skip
            lines += [f"cafile {self.ca_file}", f"certfile {self.ca_file}", f"keyfile {key}"]
        self.config = directory / "mosquitto.conf"
        self.config.write_text("\n".join(lines) + "\n")
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 10.0) -> Mosquitto:
        self.process = subprocess.Popen(
            [str(MOSQUITTO), "-c", str(self.config)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"mosquitto exited: {self.log()}")
            with (
                contextlib.suppress(OSError),
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2),
            ):
                return self
            time.sleep(0.02)
        self.stop()
        raise RuntimeError(f"mosquitto did not listen on {self.port}: {self.log()}")

    def log(self) -> str:
        path = self.directory / "mosquitto.log"
        return path.read_text(errors="replace")[-2000:] if path.exists() else ""

    def url(self, robot_id: str = "pendulum-01", credentials: str = "", query: str = "") -> str:
        auth = f"{credentials}@" if credentials else ""
        scheme = "mqtts" if self.tls else "mqtt"
        return f"{scheme}://{auth}127.0.0.1:{self.port}/{robot_id}" + (f"?{query}" if query else "")

    def kill(self) -> None:
        """SIGKILL by PID: the broker vanishes as a crashed or unplugged one does."""
        self._signal(signal.SIGKILL)

    def stop(self) -> None:
        self._signal(signal.SIGTERM)

    def _signal(self, number: int) -> None:
        process = self.process
        if process is None:
            return
        self.process = None
        if process.poll() is None:
            os.kill(process.pid, number)
            try:
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.kill(process.pid, signal.SIGKILL)
                process.wait()
