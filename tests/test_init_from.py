"""``train --init-from RUN``: fine-tuning a run's networks on another device (a real twin run
as the source, the hardware preset as the new device)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from robotkit.cli import main

torch = pytest.importorskip("torch")

from robotkit.export.ship import trained_with  # noqa: E402
from robotkit.train import loop  # noqa: E402
from robotkit.train.config import TrainConfig  # noqa: E402
from robotkit.train.rundir import RunDir, load_torch_file  # noqa: E402

SMALL = [
    "--algo", "r-td3", "--hidden", "24,24", "--encoder-hidden", "16", "--encoder-layers", "1",
    "--batch-size", "32", "--eval-interval", "1000000", "--seed-replay", "none", "--quiet",
]  # fmt: skip
"""A source run small enough to train in seconds, in shapes no default has."""


def train(*args: str) -> str:
    done = CliRunner().invoke(main, ["train", "pendulum", *args])
    assert done.exit_code == 0, done.output
    return done.output


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 600-step r-td3 run on the default twin, checkpointed at 300 and 600 steps."""
    run_dir = tmp_path_factory.mktemp("source") / "twin-run"
    train(*SMALL, "--steps", "600", "--warmup-steps", "100", "--checkpoint-interval", "300",
          "--run-dir", str(run_dir))  # fmt: skip
    return run_dir


def fine_tune(source: Path, run_dir: Path, *args: str) -> RunDir:
    train("--init-from", str(source), "--device", "twin://hardware", "--seed", "5", "--quiet",
          "--seed-replay", "none", "--eval-interval", "1000000", "--run-dir", str(run_dir),
          *args)  # fmt: skip
    return RunDir.open(run_dir)


def test_the_fine_tuned_run_starts_from_the_source_and_its_policy_plays_the_warm_up(
    source: Path, tmp_path: Path
) -> None:
    """No update within 200 steps (warm-up 1000), no exploration noise: the run's weights are
    the source's newest checkpoint's, its encoder is the source's, and every stored action is
    what the loaded actor chose for the stored feature, not a random one."""
    tuned = fine_tune(source, tmp_path / "tuned", "--steps", "200", "--warmup-steps", "1000",
                      "--exploration-std", "0")  # fmt: skip
    origin = RunDir.open(source)
    config = tuned.config
    assert (config.hidden, config.encoder_hidden, config.encoder_layers) == ((24, 24), 16, 1)
    assert config.algo == "r-td3" and config.device == "twin://hardware" and config.seed == 5
    newest = origin.checkpoint_path()
    assert config.init_from == str(newest.resolve()) and newest.name == "step_000000600"
    assert tuned.load_encoder().content_hash() == origin.load_encoder().content_hash()

    end = tuned.checkpoint_path()
    source_weights = load_torch_file(newest / "policy.pt")
    for name, tensor in load_torch_file(end / "policy.pt").items():
        torch.testing.assert_close(tensor, source_weights[name], rtol=0, atol=0, msg=name)

    policy = origin.load_policy()
    features = np.load(end / "replay" / "features.npy")
    actions = np.load(end / "replay" / "actions.npy")
    valid = np.load(end / "replay" / "valid.npy").astype(bool).reshape(-1)
    assert valid.sum() == 200  # this run's own steps: the source's replay is not carried
    with torch.inference_mode():
        chosen = policy.actor(torch.from_numpy(features[valid])).numpy()
    np.testing.assert_allclose(actions[valid], chosen, rtol=0, atol=1e-5)
    assert np.abs(actions[valid]).max() < 1.0  # a random warm-up would reach ±1


def test_fine_tuning_updates_from_the_source_and_names_it_in_the_command(
    source: Path, tmp_path: Path
) -> None:
    """A named checkpoint folder is taken as it is; once updates run, the weights move off
    the source's; the shipped card's command line names the checkpoint."""
    first = source / "checkpoints" / "step_000000300"
    tuned = fine_tune(first, tmp_path / "tuned", "--steps", "300", "--warmup-steps", "100")
    assert tuned.config.init_from == str(first.resolve())
    before = load_torch_file(first / "policy.pt")
    after = load_torch_file(tuned.checkpoint_path() / "policy.pt")
    moved = [name for name in before if not torch.equal(before[name], after[name])]
    assert any("actor" in name for name in moved), moved
    command = trained_with(json.loads(tuned.config.to_json()))
    assert command.endswith(f"--device twin://hardware --init-from {first.resolve()}")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--hidden", "64,64"], "--hidden 64,64 differs from the --init-from run's 24,24"),
        (["--algo", "td3"], "--algo td3 differs from the --init-from run's r-td3"),
        (["--encoder-layers", "3"], "--encoder-layers 3 differs from the --init-from run's 1"),
    ],
)
def test_a_network_option_that_differs_from_the_source_is_refused_before_anything_is_written(
    source: Path, tmp_path: Path, extra: list[str], message: str
) -> None:
    run_dir = tmp_path / "tuned"
    done = CliRunner().invoke(
        main,
        ["train", "pendulum", "--init-from", str(source), "--steps", "200", *extra,
         "--run-dir", str(run_dir), "--quiet"],
    )  # fmt: skip
    assert done.exit_code != 0 and "Traceback" not in done.output, done.output
    assert message in done.output and not run_dir.exists()


def test_a_source_that_is_no_run_or_has_no_checkpoint_is_one_error(
    source: Path, tmp_path: Path
) -> None:
    not_a_run = tmp_path / "empty"
    not_a_run.mkdir()
    fresh = tmp_path / "fresh"
    shutil.copytree(source, fresh)
    shutil.rmtree(fresh / "checkpoints")
    for folder, message in [
        (tmp_path / "missing", "is not a robotkit run directory"),
        (not_a_run, "is not a robotkit run directory"),
        (fresh, "the run has no checkpoint yet to start from"),
    ]:
        run_dir = tmp_path / f"tuned-{folder.name}"
        done = CliRunner().invoke(
            main,
            ["train", "pendulum", "--init-from", str(folder), "--steps", "200",
             "--run-dir", str(run_dir), "--quiet"],
        )  # fmt: skip
        assert done.exit_code != 0 and "Traceback" not in done.output, done.output
        assert message in done.output and not run_dir.exists(), done.output


def test_another_robots_run_and_a_damaged_checkpoint_are_named(
    source: Path, tmp_path: Path
) -> None:
    done = CliRunner().invoke(
        main,
        ["train", "quadruped", "--init-from", str(source), "--steps", "200",
         "--run-dir", str(tmp_path / "q"), "--quiet"],
    )  # fmt: skip
    assert done.exit_code != 0 and "is a pendulum run, not quadruped" in done.output
    damaged = tmp_path / "damaged"
    shutil.copytree(source, damaged)
    weights = damaged / "checkpoints" / "step_000000600" / "agent.pt"
    weights.write_bytes(weights.read_bytes()[:64])
    config = TrainConfig(
        robot="pendulum", algo="r-td3", steps=100, hidden=(24, 24), encoder_hidden=16,
        encoder_layers=1, init_from=str(damaged / "checkpoints" / "step_000000600"),
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"step_000000600/agent.pt is damaged or cut short"):
        loop.Trainer(config, tmp_path / "run")
    assert not (tmp_path / "run").exists()
