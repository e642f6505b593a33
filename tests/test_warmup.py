"""The random warm-up scales with the run; a run that cannot leave it says so at start."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("torch")

from click.testing import CliRunner

from robotkit.agents.registry import ALGORITHMS
from robotkit.cli import main
from robotkit.cli.train import train as train_command
from robotkit.train.config import TrainConfig
from robotkit.train.rundir import RunDir


@pytest.mark.parametrize(
    ("algo", "steps", "expected"),
    [
        ("r-td3", 200_000, 25_000),  # the default run and its published figures
        ("td3", 100_000, 25_000),  # the ablation's runs (docs/training.md)
        ("r-td3", 20_000, 5_000),  # the README's first look: 15k steps learn
        ("sac", 2_000, 500),
        ("dqn", 200_000, 10_000),
        ("r-dqn", 20_000, 5_000),
    ],
)
def test_the_default_warm_up_takes_at_most_a_quarter_of_the_run(
    algo: str, steps: int, expected: int
) -> None:
    assert TrainConfig(algo=algo, steps=steps).resolved().warmup_steps == expected


def test_a_given_warm_up_is_kept_and_a_resume_keeps_the_recorded_one() -> None:
    assert TrainConfig(steps=20_000, warmup_steps=25_000).resolved().warmup_steps == 25_000
    stored = TrainConfig(steps=20_000).resolved()
    assert stored.resumed_with(TrainConfig(steps=200_000)).warmup_steps == 5_000


SHORT = [
    "train", "pendulum", "--algo", "td3", "--steps", "60", "--warmup-steps", "100",
    "--batch-size", "32", "--hidden", "16,16", "--eval-interval", "60", "--eval-episodes", "1",
    "--buffer-size", "500",
]  # fmt: skip


def test_a_run_that_ends_inside_its_warm_up_warns_at_start(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, [*SHORT, "--run-dir", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    assert (
        "warning: 60 steps end inside the 100-step random warm-up: no gradient update will "
        "be made" in result.output
    )
    assert RunDir.open(tmp_path / "r").config.warmup_steps == 100


def test_grad_clip_help_states_the_resolved_defaults() -> None:
    option = next(p for p in train_command.params if p.name == "grad_clip")
    assert option.help is not None
    assert "r-td3, ra-td3, r-dqn: 0.1, except on the pendulum: none" in option.help
    clipped = {"r-td3", "ra-td3", "r-dqn"}
    for robot in ("pendulum", "quadruped"):
        for algo in ALGORITHMS:
            expected = algo in clipped and robot != "pendulum"
            clip = TrainConfig(robot=robot, algo=algo).resolved().grad_clip
            assert clip == (0.1 if expected else 0.0), (robot, algo)
