"""``robotkit train ROBOT --config FILE``: settings from a TOML file or a run's config.json,
with the command line winning; a bad file is one line naming it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

from click.testing import CliRunner

from robotkit.cli import main
from robotkit.train.rundir import RunDir

TOML = """\
algo = "td3"
steps = 300
warmup-steps = 100
batch_size = 32
hidden = [16, 16]
learning-rate = 1e-3
eval-interval = 150
eval-episodes = 1
buffer-size = 2000
"""


def dry_run(*args: str) -> dict[str, object]:
    result = CliRunner().invoke(main, ["train", "pendulum", *args, "--dry-run"])
    assert result.exit_code == 0, result.output
    config: dict[str, object] = json.loads(result.stdout)
    return config


def test_a_toml_file_sets_the_options_and_the_command_line_wins(tmp_path: Path) -> None:
    path = tmp_path / "fast.toml"
    path.write_text(TOML)
    config = dry_run("--config", str(path))
    assert (config["algo"], config["steps"], config["warmup_steps"]) == ("td3", 300, 100)
    assert (config["hidden"], config["learning_rate"]) == ([16, 16], 1e-3)
    config = dry_run("--config", str(path), "--warmup-steps", "50", "--algo", "sac", "--seed", "3")
    assert (config["algo"], config["warmup_steps"], config["seed"]) == ("sac", 50, 3)
    assert config["batch_size"] == 32


def test_a_run_s_own_config_json_starts_the_same_run_again(tmp_path: Path) -> None:
    path = tmp_path / "fast.toml"
    path.write_text(TOML)
    first = CliRunner().invoke(
        main, ["train", "pendulum", "--config", str(path), "--run-dir", str(tmp_path / "a")]
    )
    assert first.exit_code == 0, first.output
    again = CliRunner().invoke(
        main,
        ["train", "pendulum", "--config", str(tmp_path / "a" / "config.json"),
         "--run-dir", str(tmp_path / "b")],
    )  # fmt: skip
    assert again.exit_code == 0, again.output
    assert RunDir.open(tmp_path / "b").config == RunDir.open(tmp_path / "a").config
    assert "300 steps" in again.output


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("typo.toml", "warmup-step = 5\n", "unknown setting 'warmup-step'"),
        ("type.toml", 'steps = "many"\n', "steps must be int, got 'many'"),
        ("cut.toml", 'algo = "td3\n', "is not valid TOML"),
        ("empty.json", "", "empty.json is empty"),
        ("cut.json", '{"algo": "td3", "ste', "cut.json is damaged or cut short"),
        ("other.toml", 'robot = "quadruped"\n', "is a config for the quadruped, not the pendulum"),
        ("notes.txt", "steps = 5\n", "a config file is .toml (or a run's config.json)"),
    ],
)
def test_a_bad_config_file_is_one_line_naming_it(
    tmp_path: Path, name: str, text: str, message: str
) -> None:
    path = tmp_path / name
    path.write_text(text)
    result = CliRunner().invoke(main, ["train", "pendulum", "--config", str(path), "--dry-run"])
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {path}"), result.output
    assert message in result.output
    assert len(result.output.strip().splitlines()) == 1, result.output


def test_config_is_refused_on_resume(tmp_path: Path) -> None:
    path = tmp_path / "fast.toml"
    path.write_text(TOML)
    result = CliRunner().invoke(
        main, ["train", "pendulum", "--config", str(path), "--run-dir", "x", "--resume"]
    )
    assert result.exit_code == 1
    assert "--config sets up a new run; --resume goes on with the run's own" in result.output


def test_dry_run_names_the_evidence_for_the_robot_s_own_defaults() -> None:
    result = CliRunner().invoke(main, ["train", "pendulum", "--algo", "r-td3", "--dry-run"])
    assert result.exit_code == 0, result.output
    notes = result.stderr.splitlines()
    assert json.loads(result.stdout)["seed_replay"] == "planner"  # stdout stays JSON
    assert any(n.startswith("default for pendulum: seed_replay planner: issue #26") for n in notes)
    assert any(
        "observation_norm typical, feature_init per-group, grad_clip 0.0: " in n for n in notes
    )
    given = CliRunner().invoke(
        main,
        ["train", "pendulum", "--seed-replay", "none", "--observation-norm", "bounds", "--dry-run"],
    )
    assert "seed_replay" not in given.stderr and "observation_norm" not in given.stderr
    assert "feature_init per-group" in given.stderr  # still the robot's own


def test_a_gym_task_dry_run_names_no_pendulum_evidence() -> None:
    result = CliRunner().invoke(main, ["train", "gym:Pendulum-v1", "--algo", "sac", "--dry-run"])
    assert result.exit_code == 0, result.output
    assert "default for gym:Pendulum-v1: observation_norm none: Fujimoto's TD3" in result.stderr
    assert "pendulum twin" not in result.stderr


def test_td3_s_target_settings_are_flags() -> None:
    config = dry_run(
        "--algo", "r-td3", "--tau", "0.01", "--policy-noise", "0.05", "--noise-clip", "0.1",
        "--policy-delay", "3",
    )  # fmt: skip
    assert (config["tau"], config["policy_noise"], config["noise_clip"]) == (0.01, 0.05, 0.1)
    assert config["policy_delay"] == 3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "sac", "--policy-noise", "0.1"], "sac does not use --policy-noise"),
        (["--algo", "dqn", "--exploration-std", "0.3"], "dqn does not use --exploration-std"),
        (["--algo", "ddpg", "--policy-delay", "3"], "ddpg does not use --policy-delay"),
        (["--algo", "r-dqn", "--tau", "0.1"], "r-dqn does not use --tau"),
    ],
)
def test_an_option_the_algorithm_ignores_is_refused(
    tmp_path: Path, args: list[str], message: str
) -> None:
    run = tmp_path / "run"
    result = CliRunner().invoke(main, ["train", "pendulum", *args, "--run-dir", str(run)])
    assert result.exit_code == 1
    assert message in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1, result.output
    assert not run.exists()


def test_a_recorded_run_with_an_ignored_option_still_resumes() -> None:
    """Runs recorded before the refusal keep loading: only a new run is checked."""
    from robotkit.train.config import TrainConfig

    recorded = dataclasses.replace(
        TrainConfig(robot="pendulum", algo="sac").resolved(), exploration_noise=0.3
    )
    stored = TrainConfig.from_json(recorded.to_json())
    assert stored.resumed_with(stored).exploration_noise == 0.3
    with pytest.raises(ValueError, match="sac does not use --exploration-std"):
        TrainConfig(robot="pendulum", algo="sac", exploration_noise=0.3).resolved()
