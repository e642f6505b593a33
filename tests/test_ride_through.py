"""Training over a real mosquitto rides through a restarted broker and a rebooted board."""

from __future__ import annotations

import csv
import dataclasses
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from broker import Mosquitto

pytest.importorskip("torch")

from robotkit.devices import DeviceTimeout
from robotkit.devices.server import DeviceServer, ServerThread
from robotkit.devices.transports.mqtt import MqttAddress, MqttTransport
from robotkit.devices.twin import make_twin
from robotkit.robots.base import RobotSpec
from robotkit.robots.pendulum import PENDULUM
from robotkit.robots.quadruped import QUADRUPED
from robotkit.train import loop
from robotkit.train.config import TrainConfig
from robotkit.train.loop import EVAL_SEED_OFFSET, Trainer, TrainingStopped, TrainResult
from robotkit.train.rundir import RunDir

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


class ShortEpisodes:
    """A device's env whose episodes end after 100 steps, and whose first evaluation
    episode (its reset seeded as the trainer seeds an evaluation) goes silent at step 30."""

    def __init__(self, env: Any, cuts: list[int]) -> None:
        self.env, self.cuts, self.steps, self.evaluating = env, cuts, 0, False

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, seed: int | None = None, **kwargs: Any) -> Any:
        self.steps, self.evaluating = 0, seed == EVAL_SEED_OFFSET
        return self.env.reset(seed=seed, **kwargs)

    def step(self, action: Any) -> Any:
        self.steps += 1
        if self.evaluating and self.steps == 30 and self.cuts:
            self.cuts.pop()
            raise DeviceTimeout("no observation for 0.5 s")
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated, truncated or self.steps >= 100, info


def test_an_evaluation_a_fault_cut_short_runs_after_the_next_episode(
    mosquitto: Mosquitto, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a robot the evaluation due at step 200 runs between episodes (at 300); cut short
    there, it is not recorded and runs again at the end of the next episode (400), not
    only when the next one falls due (600)."""
    real_make_env, cuts = loop.make_env, [1]
    monkeypatch.setattr(loop, "make_env", lambda config: ShortEpisodes(real_make_env(config), cuts))
    config = dataclasses.replace(
        tiny_run(mosquitto, patience_s=30.0, timeout_s=1.0),
        steps=450, eval_interval=200, eval_episodes=2, seed=0,
    )  # fmt: skip
    with board(mosquitto.url()):
        trainer = Trainer(config, tmp_path / "run")
        trainer.run_training()
    assert not cuts  # the fault came
    metrics = RunDir.open(tmp_path / "run").read_metrics()
    assert [row["steps"] for row in metrics if not math.isnan(row["eval_mean"])] == [400]
    (fault,) = [row for row in metrics if row["device_faults"] > 0]
    assert fault["steps"] == 300 and fault["interrupted_steps"] == 0
    assert [row["outcome"] for row in faults(tmp_path / "run")] == ["resumed"]
