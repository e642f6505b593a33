"""Exploration noise: white, pink and OU processes, and the trainer's use of them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from robotkit.agents.exploration import (
    OrnsteinUhlenbeckNoise,
    PinkNoise,
    WhiteNoise,
    make_noise,
    pink_sequence,
)
from robotkit.cli import main
from robotkit.train.config import TrainConfig
from robotkit.train.rundir import RunDir


def lag_one_correlation(series: np.ndarray) -> float:
    return float(np.corrcoef(series[:-1], series[1:])[0, 1])


def test_pink_sequences_have_unit_variance_and_1_over_f_power() -> None:
    rng = np.random.default_rng(0)
    sequences = pink_sequence(500, 400, rng)
    assert sequences.shape == (500, 400)
    assert sequences.std() == pytest.approx(1.0, abs=0.1)
    power = np.mean(np.abs(np.fft.rfft(sequences, axis=0)) ** 2, axis=1)[1:]
    frequencies = np.fft.rfftfreq(500)[1:]
    slope = np.polyfit(np.log(frequencies), np.log(power), 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.1)


def test_coloured_noise_keeps_its_std_and_moves_slowly() -> None:
    std, steps = 0.3, 20_000
    white = WhiteNoise(std, 1, np.random.default_rng(1))
    pink = PinkNoise(std, 1, np.random.default_rng(1), episode_steps=500)
    ou = OrnsteinUhlenbeckNoise(std, 1, np.random.default_rng(1))
    draws = {
        name: np.array([noise.sample()[0] for _ in range(steps)])
        for name, noise in (("white", white), ("pink", pink), ("ou", ou))
    }
    for series in draws.values():
        assert series.dtype == np.float32
        assert series.std() == pytest.approx(std, rel=0.15)
    assert abs(lag_one_correlation(draws["white"])) < 0.05
    assert lag_one_correlation(draws["pink"]) > 0.5
    assert lag_one_correlation(draws["ou"]) == pytest.approx(0.85, abs=0.05)


def test_white_noise_draws_what_td3_always_drew() -> None:
    """The Gaussian default keeps the draws (and so the runs) of earlier versions."""
    noise = WhiteNoise(0.1, 1, np.random.default_rng(7))
    before = np.random.default_rng(7)
    for _ in range(5):
        expected = before.normal(0.0, 0.1, size=1).astype(np.float32)
        np.testing.assert_array_equal(noise.sample(), expected)


def test_a_reset_starts_a_new_pink_sequence_and_ou_from_zero() -> None:
    pink = PinkNoise(0.2, 1, np.random.default_rng(2), episode_steps=50)
    first = [pink.sample()[0] for _ in range(10)]
    pink.reset()
    second = [pink.sample()[0] for _ in range(10)]
    assert first != second
    ou = OrnsteinUhlenbeckNoise(0.2, 1, np.random.default_rng(2))
    for _ in range(20):
        ou.sample()
    ou.reset()
    assert np.all(ou.state == 0.0)


def test_unknown_noise_and_bad_std_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown exploration noise 'purple'"):
        make_noise("purple", 0.1, 1, np.random.default_rng(0), 500)
    with pytest.raises(ValueError, match="exploration-noise must be one of"):
        TrainConfig(algo="td3", exploration="purple").resolved()
    with pytest.raises(ValueError, match="exploration-std must be >= 0"):
        TrainConfig(algo="td3", exploration_noise=-0.1).resolved()
    result = CliRunner().invoke(main, ["train", "pendulum", "--exploration-noise", "purple"])
    assert result.exit_code == 2
    assert "'purple' is not one of" in result.output


@pytest.mark.parametrize("kind", ["pink", "ou"])
def test_train_with_coloured_noise_records_it(tmp_path: Path, kind: str) -> None:
    pytest.importorskip("torch")
    run_dir = tmp_path / kind
    result = CliRunner().invoke(
        main,
        [
            "train", "pendulum", "--algo", "td3", "--steps", "600", "--warmup-steps", "100",
            "--batch-size", "32", "--hidden", "32,32", "--eval-interval", "600",
            "--exploration-noise", kind, "--exploration-std", "0.3", "--gamma", "0.95",
            "--run-dir", str(run_dir), "--quiet",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    config = RunDir.open(run_dir).config
    assert (config.exploration, config.exploration_noise, config.gamma) == (kind, 0.3, 0.95)
