"""A mosquitto of the caller's own on this machine, started from a config and stopped by PID.

The tests, the benches and the examples each need a real broker: one per test on a free
loopback port, one the soak bench kills and restarts on the same port, one run from the
config ``robotkit broker init`` writes. :class:`LocalBroker` is that process: it starts
``mosquitto -c CONFIG``, waits until the port accepts a connection (or says why mosquitto
exited, from its log), and stops it by its PID (SIGTERM, then SIGKILL) or kills it outright
as a crashed broker vanishes. :meth:`LocalBroker.on_loopback` writes the config too: a
listener on 127.0.0.1, Nagle's algorithm off, no persistence, the log in the folder.

As root, mosquitto would drop to its own user, which cannot read a temporary folder: the
config gets ``user root`` then (it is a broker for this machine's own tests and benches, not
one to expose).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

LOOPBACK = "127.0.0.1"


def find_mosquitto() -> str | None:
    """The mosquitto binary (on PATH, or Debian's /usr/sbin), None if not installed."""
    found = shutil.which("mosquitto")
    if found is None and Path("/usr/sbin/mosquitto").exists():
        found = "/usr/sbin/mosquitto"
    return found


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port nothing listens on at the moment (the OS's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def write_loopback_config(
    directory: Path,
    port: int | None = None,
    lines: Sequence[str] = ("allow_anonymous true",),
    tcp_nodelay: bool = True,
) -> tuple[Path, int]:
    """Write ``directory/mosquitto.conf``: a listener on 127.0.0.1 (``port``, or a free
    one), no persistence, its log in ``directory``, and ``lines``. ``tcp_nodelay=False``
    keeps mosquitto's default, Nagle's algorithm on (about 40 ms more per small round
    trip). Returns the config and the port."""
    directory.mkdir(parents=True, exist_ok=True)
    chosen = free_port() if port is None else port
    config = directory / "mosquitto.conf"
    settings = [
        f"listener {chosen} {LOOPBACK}",
        *(["set_tcp_nodelay true"] if tcp_nodelay else []),
        "persistence false",
        f"log_dest file {directory / 'mosquitto.log'}",
        *lines,
    ]
    config.write_text("\n".join(settings) + "\n")
    return config, chosen


class LocalBroker:
    """One mosquitto process from ``config``, listening on ``host:port``."""

    def __init__(self, config: Path, port: int, host: str = LOOPBACK) -> None:
        binary = find_mosquitto()
        if binary is None:
            raise RuntimeError("mosquitto is not installed (Debian package mosquitto)")
        self.binary = binary
        self.config = config
        self.port = port
        self.host = host
        self.process: subprocess.Popen[bytes] | None = None
        self.starts = 0
        """How often :meth:`start` ran (the soak bench restarts its broker)."""
        if os.geteuid() == 0 and not _names_a_user(config):
            with config.open("a") as handle:
                handle.write("user root\n")

    @classmethod
    def on_loopback(
        cls,
        directory: Path,
        port: int | None = None,
        lines: Sequence[str] = ("allow_anonymous true",),
        tcp_nodelay: bool = True,
    ) -> LocalBroker:
        """A broker from :func:`write_loopback_config` (its defaults: anonymous clients)."""
        return cls(*write_loopback_config(directory, port, lines, tcp_nodelay))

    def start(self, timeout_s: float = 10.0) -> LocalBroker:
        """Start mosquitto and wait until its port accepts; RuntimeError with its log's
        end if it exits or does not listen within ``timeout_s``."""
        with self.stderr_path.open("ab") as stderr:  # config errors come here, not the log
            self.process = subprocess.Popen(
                [self.binary, "-c", str(self.config)],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=stderr,
            )
        self.starts += 1
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                code = self.process.returncode
                self.process = None
                said = (self.log() + _tail(self.stderr_path)).strip()
                raise RuntimeError(f"mosquitto exited with {code}: {said or 'nothing said'}")
            with (
                contextlib.suppress(OSError),
                socket.create_connection((self.host, self.port), timeout=0.2),
            ):
                return self
            time.sleep(0.02)
        self.stop()
        raise RuntimeError(f"mosquitto did not listen on {self.port} within {timeout_s:g} s")

    @property
    def stderr_path(self) -> Path:
        """Where mosquitto's stderr goes: beside its config."""
        return self.config.parent / "mosquitto.stderr"

    def log(self) -> str:
        """The end of mosquitto's log file (where the config sends it), or ''."""
        path = self.log_path()
        return _tail(path) if path is not None else ""

    def log_path(self) -> Path | None:
        for line in self.config.read_text().splitlines():
            words = line.split(maxsplit=2)
            if words[:2] == ["log_dest", "file"] and len(words) == 3:
                return Path(words[2])
        return None

    def stop(self) -> None:
        """SIGTERM by PID (SIGKILL after 5 s): a clean shutdown."""
        self._signal(signal.SIGTERM)

    def kill(self) -> None:
        """SIGKILL by PID: the broker vanishes as a crashed or unplugged one does."""
        self._signal(signal.SIGKILL)

    def _signal(self, number: int) -> None:
        process, self.process = self.process, None
        if process is None:
            return
        if process.poll() is None:
            os.kill(process.pid, number)
            try:
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.kill(process.pid, signal.SIGKILL)
                process.wait()

    def __enter__(self) -> LocalBroker:
        return self if self.process is not None else self.start()

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop()


def _tail(path: Path) -> str:
    return path.read_text(errors="replace")[-2000:] if path.exists() else ""


def _names_a_user(config: Path) -> bool:
    return any(line.split()[:1] == ["user"] for line in config.read_text().splitlines())
