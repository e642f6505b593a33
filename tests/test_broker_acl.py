"""``robotkit broker init`` against a real mosquitto: who may drive which robot."""

from __future__ import annotations

import contextlib
import stat
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import tomllib
from broker import MOSQUITTO, MOSQUITTO_PASSWD, free_port
from click.testing import CliRunner

import robotkit  # noqa: F401 - registers the envs
from robotkit.cli import main
from robotkit.devices import DeviceError, DeviceTimeout, make_device
from robotkit.devices.broker_config import (
    FILES,
    BrokerFiles,
    BrokerPlan,
    TlsFiles,
    Trainer,
    check_password_line,
    password_line,
    write_broker_config,
)
from robotkit.devices.local_broker import LocalBroker
from robotkit.devices.server import DeviceServer, ServerThread
from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport
from robotkit.devices.twin import make_twin
from robotkit.protocol.codec import Action, Codec
from robotkit.protocol.messages import RobotKind
from robotkit.robots.pendulum import PENDULUM

pytestmark = pytest.mark.broker

FAST = "period=0&timeout=5"
"""Lockstep; 5 s for an answer (a healthy one takes milliseconds: the margin is for a loaded
host, where 2 s once ran out during the opening PING)."""
PLAN = BrokerPlan(
    boards=("pendulum-01", "pendulum-02"),
    trainers=(Trainer("alice", ("pendulum-01",)), Trainer("mallory", ("pendulum-02",))),
    host="127.0.0.1",
    bind="127.0.0.1",
)


@dataclass
class Broker:
    """mosquitto run from a generated config, stopped by PID."""

    plan: BrokerPlan
    files: BrokerFiles
    process: LocalBroker

    def url(self, user: str | None, robot_id: str = "pendulum-01", query: str = FAST) -> str:
        """``user``'s URL with its password; None: no credentials at all."""
        if user is None:
            return f"mqtt://127.0.0.1:{self.plan.listener_port}/{robot_id}?{query}"
        url = self.plan.url(user, robot_id, self.password(user))
        return url + ("&" if "?" in url else "?") + query

    def password(self, user: str) -> str:
        return next(a.password for a in self.files.accounts if a.user == user)

    def log_shows(self, text: str, timeout_s: float = 2.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.files.log.exists() and text in self.files.log.read_text(errors="replace"):
                return True
            time.sleep(0.02)
        return False


@contextlib.contextmanager
def running(folder: Path, plan: BrokerPlan) -> Iterator[Broker]:
    if MOSQUITTO is None:
        pytest.skip("mosquitto is not installed")
    files = write_broker_config(folder, plan)
    with LocalBroker(files.config, plan.listener_port) as process:
        yield Broker(plan, files, process)


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    plan = BrokerPlan(PLAN.boards, PLAN.trainers, free_port(), PLAN.host, PLAN.bind)
    with running(tmp_path / "broker", plan) as started:
        yield started


def serve(url: str) -> ServerThread:
    twin = make_twin(PENDULUM, "twin", discrete=False)
    transport = MqttTransport(MqttAddress.parse(url), role="device")
    return ServerThread(DeviceServer(twin, transport, lockstep=True))  # type: ignore[arg-type]


def _wait(condition: Callable[[], bool], timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


def _drive(url: str, steps: int = 5) -> list[float]:
    """Reset and push the servo right; the servo commands the twin reports."""
    env = gym.make("robotkit/Pendulum-v0", device=url)
    try:
        env.reset(seed=0)
        return [float(env.step(np.ones(1, np.float32))[0][5]) for _ in range(steps)]
    finally:
        env.close()


def test_the_owner_drives_the_twin(broker: Broker) -> None:
    with serve(broker.url("board-pendulum-01")) as server:
        commands = _drive(broker.url("trainer-alice"))
    assert commands == sorted(commands) and commands[-1] > commands[0] > 0.05, commands
    assert server.stats.actions == 5 and server.stats.episodes == 1


def test_no_credentials_are_refused_at_connect_and_logged(broker: Broker) -> None:
    with pytest.raises(DeviceError, match="refused the connection"):
        make_device(PENDULUM, broker.url(None))
    wrong = broker.url("trainer-alice").replace(broker.password("trainer-alice"), "wrong")
    with pytest.raises(DeviceError, match="user name and password"):
        make_device(PENDULUM, wrong)
    assert broker.log_shows("not authorised")


def test_another_trainer_moves_nothing_and_is_logged(broker: Broker) -> None:
    with serve(broker.url("board-pendulum-01")) as server:
        env = gym.make("robotkit/Pendulum-v0", device=broker.url("trainer-alice"))
        try:
            env.reset(seed=0)  # an episode is open: a delivered action would be taken
            with pytest.raises(DeviceTimeout, match="no answer to PING"):
                make_device(PENDULUM, broker.url("trainer-mallory", query="command_timeout=0.3"))
            rogue = MqttTransport(MqttAddress.parse(broker.url("trainer-mallory")))
            codec = Codec(RobotKind.PENDULUM)
            try:
                for seq in range(1, 21):
                    rogue.send(codec.encode(Action(np.ones(1, np.float32)), seq=seq))
                rogue.publish_raw("cmd", b"\x00garbage", qos=1)
                assert broker.log_shows("'robotkit/pendulum-01/action'")
            finally:
                rogue.close()
            time.sleep(0.1)  # what the broker would have passed on has arrived by now
            assert server.stats.actions == 0
            assert sum(server.stats.rejected.values()) == 0  # not even seen and refused
            obs, *_ = env.step(np.zeros(1, np.float32))  # the owner still drives it
            assert server.stats.actions == 1 and abs(float(obs[5])) < 0.01  # still at rest
        finally:
            env.close()
    log = broker.files.log.read_text()
    denied = [line for line in log.splitlines() if "Denied PUBLISH" in line]
    assert any("robotkit/pendulum-01/action" in line for line in denied)
    assert any("robotkit/pendulum-01/cmd" in line for line in denied)


def test_a_board_cannot_speak_for_another_and_a_trainer_reads_only_its_own(
    broker: Broker,
) -> None:
    alice = MqttTransport(MqttAddress.parse(broker.url("trainer-alice")))
    mallory = MqttTransport(MqttAddress.parse(broker.url("trainer-mallory")))  # subscribes 01
    impostor = MqttTransport(MqttAddress.parse(broker.url("board-pendulum-02")), role="device")
    board = MqttTransport(MqttAddress.parse(broker.url("board-pendulum-01")), role="device")
    try:
        impostor.publish_raw("obs", b"forged", qos=1)
        assert alice.receive(0.3) is None
        assert broker.log_shows("'robotkit/pendulum-01/obs'")
        board.publish_raw("obs", b"genuine", qos=1)
        assert alice.receive(2.0) == b"genuine"
        assert mallory.receive(0.3) is None  # subscribed, yet not delivered
        assert _wait(lambda: alice.device_status == "online")
        assert mallory.device_status is None
    finally:
        for transport in (alice, mallory, impostor, board):
            transport.close()


def test_tls_with_the_ca_in_the_url(tmp_path: Path) -> None:
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
         "-nodes", "-keyout", str(key), "-out", str(cert), "-days", "2", "-subj",
         "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
        check=True,
        capture_output=True,
    )  # fmt: skip
    plan = BrokerPlan(PLAN.boards, PLAN.trainers, free_port(), PLAN.host, PLAN.bind)
    plan = BrokerPlan(**{**plan.__dict__, "tls": TlsFiles(cert, key)})
    with running(tmp_path / "broker", plan) as broker:
        url = broker.url("trainer-alice")
        assert url.startswith("mqtts://") and f"?ca={cert}&" in url
        with serve(broker.url("board-pendulum-01")):
            assert _drive(url, steps=2)[-1] > 0


def test_passwords_are_what_mosquitto_passwd_writes(tmp_path: Path) -> None:
    line = password_line("alice", "s3cret", salt=b"0123456789ab")
    assert line.startswith("alice:$7$101$MDEyMzQ1Njc4OWFi$")
    assert check_password_line(line, "s3cret") and not check_password_line(line, "s3creT")
    if MOSQUITTO_PASSWD is None:
        pytest.skip("mosquitto_passwd is not installed")
    file = tmp_path / "passwords"
    file.touch(mode=0o600)
    subprocess.run([MOSQUITTO_PASSWD, "-b", str(file), "alice", "s3cret"], check=True)
    assert check_password_line(file.read_text(), "s3cret")


def test_init_writes_private_credentials_and_prints_the_urls(tmp_path: Path) -> None:
    out = tmp_path / "out"
    args = ["broker", "init", str(out), "--board", "pendulum-01", "--board", "quad-01",
            "--trainer", "alice=pendulum-01,quad-01", "--host", "broker.lan"]  # fmt: skip
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert f"mosquitto -c {out.resolve() / 'mosquitto.conf'}" in result.output
    assert "mqtt://trainer-alice@broker.lan:1883/quad-01" in result.output
    assert "mqtt://board-quad-01@broker.lan:1883/quad-01" in result.output
    for name in ("passwords", "credentials.toml"):
        assert stat.S_IMODE((out / name).stat().st_mode) == 0o600
    credentials = tomllib.loads((out / "credentials.toml").read_text())
    alice = credentials["users"]["trainer-alice"]
    assert alice["robots"] == ["pendulum-01", "quad-01"]
    assert alice["password"] not in result.output
    lines = dict(line.split(":", 1) for line in (out / "passwords").read_text().splitlines())
    assert check_password_line(f"x:{lines['trainer-alice']}", alice["password"])
    assert "user trainer-alice\ntopic write robotkit/pendulum-01/action\n" in (
        (out / "acl").read_text()
    )
    again = CliRunner().invoke(main, [*args, "--force"])
    assert again.exit_code == 0, again.output
    assert tomllib.loads((out / "credentials.toml").read_text()) != credentials  # new passwords


BAD = {
    "unknown board": (["--board", "p1", "--trainer", "alice=p2"], "owns 'p2', which is not"),
    "bad robot id": (["--board", "pendulum/01"], "bad robot id 'pendulum/01'"),
    "wildcard id": (["--board", "pendulum-#"], "bad robot id"),
    "id too long for the board": (["--board", "p" * 27], "use 1 to 26 letters"),
    "bad trainer": (["--board", "p1", "--trainer", "alice"], "use NAME=BOARD"),
    "no board": (["--trainer", "alice=p1"], "at least one board"),
    "cert without key": (["--board", "p1", "--tls-cert", "CERT"], "both --tls-cert and --tls-key"),
    "not a cert": (["--board", "p1", "--tls-cert", "KEY", "--tls-key", "KEY"], "not a PEM"),
    "missing key": (["--board", "p1", "--tls-cert", "CERT", "--tls-key", "NONE"], "--tls-key"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, case: str) -> None:
    (tmp_path / "cert.pem").write_text("-----BEGIN CERTIFICATE-----\nx\n")
    (tmp_path / "key.pem").write_text("-----BEGIN PRIVATE KEY-----\nx\n")
    files = {"CERT": "cert.pem", "KEY": "key.pem", "NONE": "absent.pem"}
    args, message = BAD[case]
    args = [str(tmp_path / files[a]) if a in files else a for a in args]
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["broker", "init", str(out), *args])
    assert result.exit_code == 1 and result.exception is not None
    assert isinstance(result.exception, SystemExit)
    assert message in result.output and len(result.output.strip().splitlines()) == 1
    assert not out.exists()


def test_an_earlier_init_or_an_unwritable_folder_is_refused(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "out"
    assert runner.invoke(main, ["broker", "init", str(out), "--board", "p1"]).exit_code == 0
    before = {name: (out / name).read_text() for name in FILES}
    result = runner.invoke(main, ["broker", "init", str(out), "--board", "p2"])
    assert result.exit_code == 1 and "already holds mosquitto.conf" in result.output
    assert {name: (out / name).read_text() for name in FILES} == before
    (tmp_path / "file").write_text("")
    result = runner.invoke(main, ["broker", "init", str(tmp_path / "file" / "out"), "--board", "p"])
    assert result.exit_code == 1 and "cannot write to" in result.output
    result = runner.invoke(main, ["broker", "init", str(tmp_path / "file"), "--board", "p"])
    assert result.exit_code == 1 and "is a file, not a folder" in result.output
