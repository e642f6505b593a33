"""Training over a real mosquitto rides through a restarted broker and a rebooted board."""

from __future__ import annotations

import csv
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from broker import Mosquitto

pytest.importorskip("torch")

from robotkit.devices.server import DeviceServer, ServerThread
from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport
from robotkit.devices.twin import make_twin
from robotkit.robots.base import RobotSpec
from robotkit.robots.pendulum import PENDULUM
from robotkit.robots.quadruped import QUADRUPED
from robotkit.train.config import TrainConfig
from robotkit.train.loop import Trainer, TrainingStopped, TrainResult

pytestmark = pytest.mark.broker


def board(url: str, robot: RobotSpec = PENDULUM) -> ServerThread:
    """A served twin: a fresh board (a new MCU, new sequence numbers) each call."""
    twin = make_twin(robot, "twin", discrete=False)
    transport = MqttTransport(MqttAddress.parse(url), role="device", wait_for_broker=True)
    return ServerThread(DeviceServer(twin, transport, lockstep=True))


def train_in_background(
    trainer: Trainer,
) -> tuple[threading.Thread, list[TrainResult | BaseException]]:
    """The run on a thread; its result, or what it raised, lands in the list."""
    outcome: list[TrainResult | BaseException] = []

    def run() -> None:
        try:
            outcome.append(trainer.run_training())
        except BaseException as error:  # the test reads it
            outcome.append(error)

    thread = threading.Thread(target=run)
    thread.start()
    return thread, outcome


def wait_for(condition: Callable[[], bool], timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def tiny_run(broker: Mosquitto, patience_s: float, timeout_s: float) -> TrainConfig:
    """900 td3 steps over ``broker``, evaluating and checkpointing never on their own."""
    return TrainConfig(
        algo="td3", steps=900, warmup_steps=100, batch_size=32, hidden=(32, 32),
        eval_interval=10**6, checkpoint_interval=10**6, device_patience_s=patience_s,
        device=broker.url(query=f"period=0&timeout={timeout_s:g}"),
    )  # fmt: skip


def faults(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "faults.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.slow  # about 12 s idle, 26 s on a loaded machine
def test_training_rides_through_a_broker_restart_and_a_board_reboot(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    config = tiny_run(mosquitto, patience_s=30.0, timeout_s=1.0)
    first_board = board(mosquitto.url())
    first_board.__enter__()
    second_board: ServerThread | None = None
    try:
        trainer = Trainer(config, tmp_path / "run")
        thread, results = train_in_background(trainer)
        wait_for(lambda: trainer.step >= 200)
        mosquitto.kill()  # the broker crashes ...
        time.sleep(1.0)
        mosquitto.start()  # ... and comes back on the same port
        wait_for(lambda: trainer.step >= 500)
        first_board.__exit__(None, None, None)  # the board browns out ...
        second_board = board(mosquitto.url())
        second_board.__enter__()  # ... and boots again
        thread.join(timeout=120)
        assert not thread.is_alive()
    finally:
        if second_board is not None:
            second_board.__exit__(None, None, None)
        first_board.__exit__(None, None, None)
    assert len(results) == 1 and isinstance(results[0], TrainResult)
    assert results[0].steps == 900
    rows = faults(tmp_path / "run")
    assert len(rows) >= 2 and {row["outcome"] for row in rows} == {"resumed"}
    assert any(200 <= int(row["steps"]) < 500 for row in rows)  # the broker's restart
    assert any(int(row["steps"]) >= 500 for row in rows)  # the board's reboot
    assert trainer.replay.transitions == 900  # every answered step is kept


def run_that_loses_its_board(
    mosquitto: Mosquitto, run_dir: Path, patience_s: float, replacement: RobotSpec | None = None
) -> TrainingStopped:
    """A tiny run whose board goes away at step 150 (and, with ``replacement``, another
    robot's board answers under its id): what the run stopped with."""
    config = tiny_run(mosquitto, patience_s=patience_s, timeout_s=0.5)
    served = board(mosquitto.url())
    served.__enter__()
    trainer = Trainer(config, run_dir)
    thread, outcome = train_in_background(trainer)
    replaced: ServerThread | None = None
    try:
        wait_for(lambda: trainer.step >= 150)
        served.__exit__(None, None, None)
        if replacement is not None:
            replaced = board(mosquitto.url(), replacement)
            replaced.__enter__()
        thread.join(timeout=60)
        assert not thread.is_alive()
    finally:
        served.__exit__(None, None, None)
        if replaced is not None:
            replaced.__exit__(None, None, None)
    assert len(outcome) == 1 and isinstance(outcome[0], TrainingStopped), outcome
    return outcome[0]


def test_a_device_that_stays_away_stops_the_run_after_its_patience(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    stopped = run_that_loses_its_board(mosquitto, tmp_path / "run", patience_s=2.0)
    assert "not back within --device-patience 2 s" in str(stopped)
    rows = faults(tmp_path / "run")
    assert rows[-1]["outcome"] == "gave up"
    assert float(rows[-1]["downtime_s"]) >= 2.0
    assert (tmp_path / "run" / "checkpoints" / "latest").exists()


@pytest.mark.slow  # about 10 s on a loaded machine
def test_a_board_that_comes_back_as_another_robot_stops_the_run_at_once(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    """A refusal is not waited out: the run stops with the reason, its steps checkpointed."""
    stopped = run_that_loses_its_board(mosquitto, tmp_path / "run", 60.0, QUADRUPED)
    assert "is a quadruped, not a pendulum" in str(stopped)
    rows = faults(tmp_path / "run")
    assert rows[-1]["outcome"] == "refused" and "is a quadruped" in rows[-1]["error"]
    assert float(rows[-1]["downtime_s"]) < 30.0  # not the 60 s patience
    latest = (tmp_path / "run" / "checkpoints" / "latest").read_text().strip()
    assert int(latest.rsplit("_", 1)[-1]) == stopped.step >= 150  # nothing answered is lost
