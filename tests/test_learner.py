"""Updates beside the control loop: the background learner and a threaded training run."""

from __future__ import annotations

import csv
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robotkit.train import TrainConfig
from robotkit.train.learner import BackgroundLearner
from robotkit.train.loop import Trainer


def tiny(**changes: Any) -> TrainConfig:
    base = {
        "robot": "pendulum",
        "algo": "r-td3",
        "steps": 600,
        "warmup_steps": 100,
        "batch_size": 32,
        "hidden": (32, 32),
        "encoder_hidden": 16,
        "eval_interval": 600,
        "eval_episodes": 1,
        "checkpoint_interval": 300,
    }
    return TrainConfig(**{**base, **changes})


class GatedAgent:
    """The real agent, whose updates wait for a gate to open (to see who waits for whom)."""

    def __init__(self, agent: Any) -> None:
        self.agent = agent
        self.gate = threading.Event()
        self.updates = 0

    def update(self, batch: Any, step: int) -> None:
        self.gate.wait(timeout=30)
        self.agent.update(batch, step)
        self.updates += 1


def test_owing_an_update_does_not_wait_for_it(tmp_path: Path) -> None:
    trainer = Trainer(tiny(steps=64, warmup_steps=64), tmp_path / "run")
    trainer.run_training()  # fills the replay with 64 random transitions
    gated = GatedAgent(trainer.agent)
    learner = BackgroundLearner(gated, trainer.replay, 32, np.random.default_rng(0))
    try:
        learner.owe(65)
        learner.owe(66)  # the loop goes on while the first update is held at the gate
        assert gated.updates == 0
        gated.gate.set()
        learner.drain()  # a checkpoint waits for every owed update
        assert gated.updates == 2 and learner.backlog == 0
    finally:
        learner.close()


def test_a_failing_update_surfaces_in_the_loop(tmp_path: Path) -> None:
    class Broken:
        def update(self, batch: Any, step: int) -> None:
            raise FloatingPointError("loss is NaN")

    trainer = Trainer(tiny(steps=64, warmup_steps=64), tmp_path / "run")
    trainer.run_training()
    learner = BackgroundLearner(Broken(), trainer.replay, 32, np.random.default_rng(0))
    try:
        learner.owe(65)
        with pytest.raises(RuntimeError, match="learner thread failed: loss is NaN"):
            learner.drain()
    finally:
        learner.close()


def test_threaded_training_learns_checkpoints_and_resumes(tmp_path: Path) -> None:
    run = tmp_path / "run"
    config = tiny(learner="thread")
    trainer = Trainer(config, run)
    result = trainer.run_training()
    assert result.steps == 600
    assert trainer.learner is None  # closed at the end
    with (run / "metrics.csv").open() as metrics:
        rows = list(csv.DictReader(metrics))
    assert any(row.get("critic_loss") not in (None, "") for row in rows)
    resumed = Trainer(TrainConfig(**{**config.__dict__, "steps": 700}), run, resume=True)
    assert resumed.run_training().steps == 700


def test_auto_learner_is_inline_on_the_twin_and_threaded_on_hardware() -> None:
    assert not tiny().learner_thread()
    assert tiny(device="mqtt://127.0.0.1:1883/pendulum-01").learner_thread()
    assert not tiny(device="serial:///dev/ttyACM0", learner="inline").learner_thread()
    with pytest.raises(ValueError, match="learner must be one of"):
        tiny(learner="gpu").validate()
