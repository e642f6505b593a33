"""Who may drive the robot: a mosquitto config with one user per board and per trainer.

``robotkit broker init`` writes four files into a folder: ``mosquitto.conf`` (no anonymous
login, TCP_NODELAY, a log that records refused logins and denied publishes),
``passwords`` (mosquitto 2.0's ``$7$`` PBKDF2-SHA512 hashes, made here so that
``mosquitto_passwd`` need not be installed), ``acl`` and ``credentials.toml`` (mode 0600:
each user's random password and device URLs).

The ACL gives board ``board-<id>`` write access to its readings (obs, event, status) and
read access to its actions and commands; trainer ``trainer-<name>`` the reverse, for the
boards it owns only. mosquitto 2.0 answers a denied publish with nothing the client sees
(QoS 0) or an error code paho ignores (QoS 1), drops it, and logs ``Denied PUBLISH`` at
its debug level; a subscription to a topic the user may not read is accepted and never
delivers.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import secrets
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal
from urllib.parse import quote

from robotkit.atomic import atomic_write_text
from robotkit.devices.transports.mqtt import SUBSCRIBES

NAME = re.compile(r"[A-Za-z0-9_-]+")
"""A robot id or trainer name (the firmware's robot id characters): it goes into topics,
user names, the ACL and TOML keys."""
ROBOT_ID_LENGTH = 26
"""The firmware takes 32, but the board's user ``board-<id>`` must fit its 32-character
``mqtt_user``."""
TRAINER_NAME_LENGTH = 32

BOARD_PUBLISHES = SUBSCRIBES["host"]
"""What a board publishes is what the host subscribes: obs, event, status."""
TRAINER_PUBLISHES = SUBSCRIBES["device"]
"""What a trainer publishes is what the board subscribes: action, cmd."""

FILES = ("mosquitto.conf", "passwords", "acl", "credentials.toml")
"""What :func:`write_broker_config` writes into its folder."""
LOG_NAME = "mosquitto.log"

PBKDF2_ITERATIONS = 101
"""mosquitto_passwd 2.0's default; the passwords are random, so stretching adds nothing."""
_SALT_BYTES = 12
_HASH_BYTES = 64

Role = Literal["board", "trainer"]


class BrokerConfigError(ValueError):
    """A user mistake in what to write (a name, an owner, a TLS file, the folder)."""


def _check_name(kind: str, name: str, longest: int) -> str:
    if not NAME.fullmatch(name) or len(name) > longest:
        raise BrokerConfigError(f"bad {kind} {name!r}: use 1 to {longest} letters, digits, _ or -")
    return name


@dataclass(frozen=True)
class Trainer:
    """A trainer and the boards it may drive."""

    name: str
    """Its MQTT user is ``trainer-<name>``."""
    boards: tuple[str, ...]
    """Robot ids it owns."""

    @classmethod
    def parse(cls, text: str) -> Trainer:
        """``alice=pendulum-01[,quad-01...]``."""
        name, equals, owned = text.partition("=")
        boards = tuple(board.strip() for board in owned.split(",") if board.strip())
        if not equals or not name.strip() or not boards:
            raise BrokerConfigError(
                f"bad trainer {text!r}: use NAME=BOARD[,BOARD...], e.g. alice=pendulum-01"
            )
        return cls(_check_name("trainer name", name.strip(), TRAINER_NAME_LENGTH), boards)

    @property
    def user(self) -> str:
        return f"trainer-{self.name}"


def board_user(robot_id: str) -> str:
    """The MQTT user of a board."""
    return f"board-{robot_id}"


@dataclass(frozen=True)
class TlsFiles:
    """The broker's certificate, for an ``mqtts://`` listener."""

    cert: Path
    """PEM certificate the broker presents (its name must match ``host``)."""
    key: Path
    """PEM private key of ``cert``."""
    ca: Path | None = None
    """CA that signed ``cert``; None for a self-signed one (clients then trust ``cert``)."""

    @property
    def client_ca(self) -> Path:
        """What the clients' URLs name in ``?ca=``."""
        return self.ca or self.cert


@dataclass(frozen=True)
class BrokerPlan:
    """What ``robotkit broker init`` writes, validated."""

    boards: tuple[str, ...]
    """Robot ids, one board user each."""
    trainers: tuple[Trainer, ...] = ()
    """Trainer users and the boards each owns."""
    port: int | None = None
    """Listener port; None: 1883, or 8883 with TLS."""
    host: str = "localhost"
    """The broker's name as the clients reach it (in the URLs; the certificate's name)."""
    bind: str | None = None
    """Address the listener binds; None: every interface."""
    tls: TlsFiles | None = None
    """The listener speaks TLS with these files."""
    log_denials: bool = True
    """Log at mosquitto's debug level, the only one with ``Denied PUBLISH`` lines (it also
    logs every message: about 60 MB an hour for a pendulum in real time)."""

    def __post_init__(self) -> None:
        if not self.boards:
            raise BrokerConfigError("name at least one board (--board ROBOT_ID)")
        for board in self.boards:
            _check_name("robot id", board, ROBOT_ID_LENGTH)
        _check_unique("board", self.boards)
        _check_unique("trainer", tuple(trainer.name for trainer in self.trainers))
        for trainer in self.trainers:
            for board in trainer.boards:
                if board not in self.boards:
                    raise BrokerConfigError(
                        f"trainer {trainer.name} owns {board!r}, which is not a --board "
                        f"(boards: {', '.join(self.boards)})"
                    )
        if self.port is not None and not 1 <= self.port <= 65535:
            raise BrokerConfigError(f"bad port {self.port}: use 1 to 65535")
        if not self.host or any(c in self.host for c in "/@:?# \n"):
            raise BrokerConfigError(f"bad host {self.host!r}: a host name or IPv4 address")
        if self.bind is not None and not re.fullmatch(r"[A-Za-z0-9.:_-]+", self.bind):
            raise BrokerConfigError(f"bad --bind {self.bind!r}: an address of this machine")
        if self.tls is not None:
            if any("\n" in str(path) for path in (self.tls.cert, self.tls.key, self.tls.ca)):
                raise BrokerConfigError("a TLS file name with a line break")
            _check_pem("--tls-cert", self.tls.cert, "CERTIFICATE")
            _check_pem("--tls-key", self.tls.key, "PRIVATE KEY")
            if self.tls.ca is not None:
                _check_pem("--tls-ca", self.tls.ca, "CERTIFICATE")

    @property
    def listener_port(self) -> int:
        return self.port if self.port is not None else 8883 if self.tls else 1883

    def url(self, user: str, robot_id: str, password: str | None = None) -> str:
        """The device URL ``user`` opens ``robot_id`` with; without ``password`` the client
        takes it from ``$ROBOTKIT_MQTT_PASSWORD``."""
        scheme = "mqtts" if self.tls else "mqtt"
        auth = f"{user}:{password}" if password else user
        query = f"?ca={quote(str(self.tls.client_ca))}" if self.tls else ""
        return f"{scheme}://{auth}@{self.host}:{self.listener_port}/{robot_id}{query}"


def _check_unique(kind: str, names: tuple[str, ...]) -> None:
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise BrokerConfigError(f"{kind} {name!r} is named twice")
        seen.add(name)


def _check_pem(option: str, path: Path, label: str) -> None:
    try:
        text = path.read_text(errors="replace")
    except OSError as error:
        raise BrokerConfigError(f"{option} {path}: {error.strerror or error}") from None
    if "-----BEGIN " not in text or label not in text:
        raise BrokerConfigError(f"{option} {path} is not a PEM file holding a {label.lower()}")


@dataclass(frozen=True)
class Account:
    """One MQTT user and what it may touch."""

    user: str
    password: str
    role: Role
    robot_ids: tuple[str, ...]
    """The board's own id, or the boards a trainer owns."""


def make_accounts(plan: BrokerPlan) -> tuple[Account, ...]:
    """A fresh random password for each board and trainer."""
    boards = [Account(board_user(b), _new_password(), "board", (b,)) for b in plan.boards]
    trainers = [Account(t.user, _new_password(), "trainer", t.boards) for t in plan.trainers]
    return (*boards, *trainers)


def _new_password() -> str:
    return secrets.token_urlsafe(18)  # 144 bits, URL-safe: goes into a device URL as is


def password_line(user: str, password: str, salt: bytes | None = None) -> str:
    """One line of a mosquitto 2.0 password file: ``user:$7$iterations$salt$hash``."""
    salt = secrets.token_bytes(_SALT_BYTES) if salt is None else salt
    digest = hashlib.pbkdf2_hmac("sha512", password.encode(), salt, PBKDF2_ITERATIONS, _HASH_BYTES)
    encoded = base64.b64encode(salt).decode(), base64.b64encode(digest).decode()
    return f"{user}:$7${PBKDF2_ITERATIONS}${encoded[0]}${encoded[1]}"


def check_password_line(line: str, password: str) -> bool:
    """Whether ``line`` (``user:$7$...``, as mosquitto_passwd writes it) holds ``password``."""
    _, _, hashed = line.strip().partition(":")
    fields = hashed.split("$")
    if len(fields) != 5 or fields[1] != "7":
        return False
    salt, expected = base64.b64decode(fields[3]), base64.b64decode(fields[4])
    digest = hashlib.pbkdf2_hmac("sha512", password.encode(), salt, int(fields[2]), len(expected))
    return secrets.compare_digest(digest, expected)


def acl_text(plan: BrokerPlan) -> str:
    """mosquitto's ACL file: each user may touch only its own board's topics."""
    lines = [
        "# robotkit: written by `robotkit broker init`. A user may touch only what is",
        "# listed under it; anything else is denied (and logged at debug level).",
    ]
    for board in plan.boards:
        lines += ["", f"# board {board}: publishes its readings, reads its actions and commands"]
        lines += [f"user {board_user(board)}"]
        lines += [f"topic write robotkit/{board}/{t}" for t in BOARD_PUBLISHES]
        lines += [f"topic read robotkit/{board}/{t}" for t in TRAINER_PUBLISHES]
    for trainer in plan.trainers:
        lines += ["", f"# trainer {trainer.name}: drives {', '.join(trainer.boards)}"]
        lines += [f"user {trainer.user}"]
        for board in trainer.boards:
            lines += [f"topic write robotkit/{board}/{t}" for t in TRAINER_PUBLISHES]
            lines += [f"topic read robotkit/{board}/{t}" for t in BOARD_PUBLISHES]
    return "\n".join(lines) + "\n"


def mosquitto_conf_text(plan: BrokerPlan, folder: Path) -> str:
    """The broker's config; ``folder`` (absolute) holds the password file, ACL and log."""
    bind = f" {plan.bind}" if plan.bind else ""
    lines = [
        "# robotkit: written by `robotkit broker init`.",
        f"# Start the broker: mosquitto -c {folder / 'mosquitto.conf'}",
        "# Run it as the user who owns this folder (the password file is mode 0600).",
        "per_listener_settings false",
        f"listener {plan.listener_port}{bind}",
    ]
    if plan.tls is not None:
        lines += [f"certfile {plan.tls.cert}", f"keyfile {plan.tls.key}"]
        if plan.tls.ca is not None:
            lines += [f"cafile {plan.tls.ca}"]
    lines += [
        "set_tcp_nodelay true",
        "allow_anonymous false",
        f"password_file {folder / 'passwords'}",
        f"acl_file {folder / 'acl'}",
        "persistence false",
        "",
        "# Refused logins are logged at notice level, denied publishes only at debug",
        "# ('Denied PUBLISH from ...'); debug also logs every message passed on.",
        f"log_dest file {folder / LOG_NAME}",
        "log_type error",
        "log_type warning",
        "log_type notice",
        "log_type information",
        "log_type debug" if plan.log_denials else "# log_type debug",
        "connection_messages true",
        "log_timestamp_format %Y-%m-%dT%H:%M:%S",
    ]
    return "\n".join(lines) + "\n"


def credentials_text(plan: BrokerPlan, accounts: tuple[Account, ...]) -> str:
    """TOML: each user's password and device URLs (keep it private)."""
    lines = [
        "# robotkit: written by `robotkit broker init`. Secret: each user's password.",
        "# A URL without password takes it from $ROBOTKIT_MQTT_PASSWORD.",
        "",
        "[broker]",
        f"host = {_toml(plan.host)}",
        f"port = {plan.listener_port}",
        f"tls = {'true' if plan.tls else 'false'}",
    ]
    for account in accounts:
        urls = ", ".join(_toml(plan.url(account.user, robot)) for robot in account.robot_ids)
        lines += [
            "",
            f"[users.{_toml(account.user)}]",
            f"role = {_toml(account.role)}",
            f"password = {_toml(account.password)}",
            f"robots = [{', '.join(_toml(robot) for robot in account.robot_ids)}]",
            f"urls = [{urls}]",
        ]
    return "\n".join(lines) + "\n"


def _toml(text: str) -> str:
    return json.dumps(text)  # a JSON string of printable text is a TOML basic string


@dataclass(frozen=True)
class BrokerFiles:
    """What :func:`write_broker_config` wrote."""

    folder: Path
    """Absolute."""
    accounts: tuple[Account, ...]

    @property
    def config(self) -> Path:
        return self.folder / "mosquitto.conf"

    @property
    def log(self) -> Path:
        return self.folder / LOG_NAME

    @property
    def credentials(self) -> Path:
        return self.folder / "credentials.toml"


def write_broker_config(folder: Path, plan: BrokerPlan, force: bool = False) -> BrokerFiles:
    """Write the four :data:`FILES` into ``folder`` (made if missing). Refuses, before
    writing anything, a folder that holds any of them (unless ``force``) or cannot be
    written."""
    folder = folder.expanduser().resolve()
    if "\n" in str(folder):
        raise BrokerConfigError(f"{folder!r}: a folder name with a line break")
    if folder.exists() and not folder.is_dir():
        raise BrokerConfigError(f"{folder} is a file, not a folder")
    existing = [name for name in FILES if (folder / name).exists()]
    if existing and not force:
        raise BrokerConfigError(
            f"{folder} already holds {', '.join(existing)} (--force replaces them)"
        )
    _check_writable(folder)
    accounts = make_accounts(plan)
    passwords = "".join(password_line(a.user, a.password) + "\n" for a in accounts)
    _write_private(folder / "passwords", passwords)
    _write_private(folder / "credentials.toml", credentials_text(plan, accounts))
    atomic_write_text(folder / "acl", acl_text(plan))
    atomic_write_text(folder / "mosquitto.conf", mosquitto_conf_text(plan, folder))
    return BrokerFiles(folder, accounts)


def _check_writable(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        raise BrokerConfigError(f"cannot write to {folder}: {error.strerror or error}") from None


def _write_private(path: Path, text: str) -> None:
    """Replace ``path`` atomically with a file only its owner can read, from the start."""
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)  # mode 0600
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as file:
            file.write(text)
        Path(name).replace(path)
    except BaseException:
        Path(name).unlink(missing_ok=True)
        raise
