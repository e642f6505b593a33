"""Hardware envs against a served twin: same spaces and checks as the twin, and training
over MQTT (R-TD3), including a broker killed mid-run and the run resumed."""

from __future__ import annotations

import importlib.util
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from broker import Mosquitto
from click.testing import CliRunner

import robotkit  # noqa: F401 - registers the envs
from robotkit.devices.server import DeviceServer, ServerThread, open_server

pytestmark = pytest.mark.broker

needs_trainer = pytest.mark.skipif(
    importlib.util.find_spec("torch") is None
    or importlib.util.find_spec("robotkit.train.loop") is None,
    reason="needs torch and robotkit's trainer",
)


def _served(broker: Mosquitto) -> ServerThread:
    server, _ = open_server("pendulum", mqtt_url=broker.url(), lockstep=True)
    return ServerThread(server)


@pytest.fixture
def served(mosquitto: Mosquitto) -> Iterator[DeviceServer]:
    with _served(mosquitto) as server:
        yield server


@pytest.mark.parametrize("env_id", ["robotkit/Pendulum-v0", "robotkit/PendulumDiscrete-v0"])
def test_hardware_env_has_the_twins_spaces_and_is_seeded(
    env_id: str, mosquitto: Mosquitto, served: DeviceServer
) -> None:
    """What ``check_env`` checks, except that info (timing) is deterministic: it is not,
    on hardware."""
    env = gym.make(env_id, device=mosquitto.url(query="period=0&timeout=2"))
    twin = gym.make(env_id)
    try:
        assert env.observation_space == twin.observation_space
        assert env.action_space == twin.action_space
        episodes = []
        for _ in range(2):
            observation, _ = env.reset(seed=11)
            env.action_space.seed(11)
            trace = [observation]
            for _ in range(5):
                observation, reward, terminated, truncated, _ = env.step(env.action_space.sample())
                assert env.observation_space.contains(observation)
                assert isinstance(reward, float) and not terminated and not truncated
                trace.append(observation)
            episodes.append(np.array(trace))
        np.testing.assert_array_equal(episodes[0], episodes[1])
    finally:
        env.close()
        twin.close()


def _train(url: str, run_dir: Path, steps: int, *extra: str, resume: bool = False) -> object:
    from robotkit.cli import main

    if resume:  # the run's stored config wins; only steps and device may be given
        args = ["train", "pendulum", "--device", url, "--steps", str(steps)]
        args += ["--run-dir", str(run_dir), "--resume", "--quiet"]
        return CliRunner().invoke(main, args)
    args = [
        "train",
        "pendulum",
        "--algo",
        "r-td3",
        "--device",
        url,
        "--steps",
        str(steps),
        "--warmup-steps",
        "50",
        "--batch-size",
        "16",
        "--eval-interval",
        "100000",
        "--checkpoint-interval",
        "100",
        "--encoder-hidden",
        "16",
        "--hidden",
        "32,32",
        "--run-dir",
        str(run_dir),
        "--quiet",
        *extra,
    ]
    return CliRunner().invoke(main, args)


@needs_trainer
def test_short_r_td3_training_over_mqtt(
    mosquitto: Mosquitto, served: DeviceServer, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    result = _train(mosquitto.url(query="period=0&timeout=2"), run, 120)
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    assert (run / "config.json").exists() and (run / "checkpoints").is_dir()
    assert served.stats.actions == 120


@needs_trainer
def test_broker_killed_mid_training_leaves_a_resumable_run(
    mosquitto: Mosquitto, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    url = mosquitto.url(query="period=0&timeout=1")
    with _served(mosquitto) as server:

        def kill_when_busy() -> None:
            deadline = time.monotonic() + 60
            while server.stats.actions < 150 and time.monotonic() < deadline:
                time.sleep(0.005)
            mosquitto.kill()

        killer = threading.Thread(target=kill_when_busy)
        killer.start()
        result = _train(url, run, 400, "--device-patience", "1")  # not the 120 s default
        killer.join()
    output = result.output  # type: ignore[attr-defined]
    assert result.exit_code == 1, output  # type: ignore[attr-defined]
    assert "device went silent" in output and "--resume" in output
    assert "Traceback" not in output
    assert any((run / "checkpoints").iterdir())
    mosquitto.start()  # the broker comes back on the same port
    with _served(mosquitto) as server:
        resumed = _train(url, run, 400, resume=True)
        assert resumed.exit_code == 0, resumed.output  # type: ignore[attr-defined]
        assert 0 < server.stats.actions < 400  # it went on from the checkpoint


def test_hardware_env_info_carries_timing(mosquitto: Mosquitto, served: DeviceServer) -> None:
    env = gym.make("robotkit/Pendulum-v0", device=mosquitto.url(query="period=0.01&timeout=2"))
    try:
        env.reset(seed=0)
        infos = [env.step(np.zeros(1, np.float32))[4] for _ in range(5)]
    finally:
        env.close()
    for info in infos:
        assert info["latency_ms"] >= 0
        assert info["missed_deadline"] in (0.0, 1.0)
        assert info["dropped_frames"] == 0
    assert all(info["period_ms"] > 0 for info in infos[1:])
