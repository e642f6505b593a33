"""A controller's rollout seeds a run's replay: ``rollout --save-transitions DIR``, then
``train --seed-replay DIR`` (each episode encoded by the run's own encoder)."""

from __future__ import annotations

import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner

import robotkit.envs  # noqa: F401  (registers the env ids)
from robotkit.cli import main
from robotkit.transitions import read_transitions

torch = pytest.importorskip("torch")

from robotkit.train import loop  # noqa: E402
from robotkit.train.config import TrainConfig  # noqa: E402


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two 60-step episodes of the swing-up controller on the default twin, seed 0."""
    folder = tmp_path_factory.mktemp("rollout") / "swing-up"
    done = CliRunner().invoke(
        main,
        ["rollout", "pendulum", "--policy", "swing-up", "--episodes", "2", "--steps", "60",
         "--save-transitions", str(folder)],
    )  # fmt: skip
    assert done.exit_code == 0, done.output
    assert "wrote 120 transitions of 2 episodes" in done.output
    return folder


def tiny(folder: Path, **changes: object) -> TrainConfig:
    settings: dict[str, object] = {
        "algo": "r-td3", "steps": 300, "warmup_steps": 100, "batch_size": 32,
        "hidden": (16, 16), "eval_interval": 10**6, "seed_replay": str(folder),
    }  # fmt: skip
    settings.update(changes)
    return TrainConfig(**settings)  # type: ignore[arg-type]


def test_the_recorded_episode_is_what_the_twin_played(recorded: Path) -> None:
    """The first episode's actions, replayed on a twin reset with the rollout's seed, give
    back its observations and rewards."""
    first, second = read_transitions(recorded).episodes()
    assert (first.steps, second.steps) == (60, 60)
    assert first.observations.shape == (61, 6) and first.actions.shape == (60, 1)
    env = gym.make("robotkit/Pendulum-v0")
    observation, _ = env.reset(seed=0)
    np.testing.assert_allclose(observation, first.observations[0], rtol=0, atol=1e-6)
    for t in range(60):
        observation, reward, *_ = env.step(first.actions[t])
        np.testing.assert_allclose(observation, first.observations[t + 1], rtol=0, atol=1e-6)
        assert reward == pytest.approx(first.rewards[t], abs=1e-4)
    env.close()
    assert not np.array_equal(first.observations, second.observations)


def test_an_r_td3_run_starts_with_the_rollout_encoded_by_its_own_gru(
    recorded: Path, tmp_path: Path
) -> None:
    trainer = loop.Trainer(tiny(recorded), tmp_path / "run")
    replay, policy = trainer.replay, trainer.policy
    assert replay.transitions == 120
    first = next(read_transitions(recorded).episodes())
    np.testing.assert_array_equal(replay.actions[:60], first.actions)
    np.testing.assert_allclose(replay.rewards[:60, 0], first.rewards)
    assert replay.valid[:60].all() and not replay.valid[60]  # the episode ends at row 60
    # the features the policy's own nn.GRU gives the normalised episode, actions fed back
    observations = (torch.from_numpy(first.observations) - policy.obs_mean) / policy.obs_std
    actions = torch.from_numpy(first.actions.astype(np.float32))
    state = policy.encoder.initial_state(1)
    for t in range(61):
        if t:
            state = policy.encoder.observe_action(state, actions[t - 1 : t])
        with torch.inference_mode():
            feature, state = policy.encoder(observations[t : t + 1].float(), state)
        cached = torch.from_numpy(replay.features[t])
        torch.testing.assert_close(feature[0], cached, rtol=0, atol=1e-5, msg=f"row {t}")
    result = trainer.run_training()
    assert result.steps == 300 and trainer.replay.transitions == 420


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["quadruped", "--algo", "td3"], "holds pendulum transitions, not quadruped"),
        (["pendulum", "--algo", "dqn"], "holds continuous actions; dqn takes discrete ones"),
    ],
)
def test_transitions_that_do_not_fit_the_run_are_one_error_and_no_run(
    recorded: Path, tmp_path: Path, arguments: list[str], message: str
) -> None:
    run_dir = tmp_path / "run"
    done = CliRunner().invoke(
        main,
        ["train", *arguments, "--steps", "200", "--seed-replay", str(recorded),
         "--run-dir", str(run_dir), "--quiet"],
    )  # fmt: skip
    assert done.exit_code != 0 and "Traceback" not in done.output
    assert message in done.output and not run_dir.exists()


def test_a_damaged_episode_file_is_named(recorded: Path, tmp_path: Path) -> None:
    damaged = tmp_path / "damaged"
    shutil.copytree(recorded, damaged)
    episode = damaged / "episode_0001.npz"
    episode.write_bytes(episode.read_bytes()[:100])
    with pytest.raises(ValueError, match=r"episode_0001.npz cannot be read back"):
        loop.Trainer(tiny(damaged), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_saving_into_a_folder_that_holds_files_is_refused_before_any_episode(
    tmp_path: Path,
) -> None:
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "notes.txt").write_text("mine")
    done = CliRunner().invoke(
        main, ["rollout", "pendulum", "--save-transitions", str(tmp_path / "taken")]
    )
    assert done.exit_code != 0 and "is not an empty folder" in done.output
    assert "episode 0" not in done.output
    assert sorted(p.name for p in (tmp_path / "taken").iterdir()) == ["notes.txt"]


def test_an_episode_of_other_widths_is_named(recorded: Path, tmp_path: Path) -> None:
    """A file whose observations are not the pendulum's six (edited, or from another kit)."""
    odd = tmp_path / "odd"
    shutil.copytree(recorded, odd)
    episode = next(read_transitions(odd).episodes())
    np.savez(
        odd / "episode_0000.npz",
        observations=episode.observations[:, :5], actions=episode.actions,
        rewards=episode.rewards, terminated=episode.terminated,
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"episode_0000.npz holds \(5,\) observations"):
        loop.Trainer(tiny(odd), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow  # three planner episodes: 20-100 s, with the load
def test_seed_replay_planner_plays_the_planner_first_and_seeds_from_it(tmp_path: Path) -> None:
    """``--seed-replay planner:1``: one planner episode on the run's twin, seeded ``seed +
    1000``, kept in RUN/planner-transitions and in replay before the first step. A restart
    before the first checkpoint reuses the finished folder instead of planning again; a
    half-made one (the start was stopped while planning) is cleared and played afresh."""
    from robotkit.train.planner_seed import FOLDER, PLANNER_SEED_OFFSET

    run = tmp_path / "run"
    config = tiny(tmp_path, seed_replay="planner:1", seed=3)
    trainer = loop.Trainer(config, run)
    assert trainer.replay.transitions == 500  # the planner's one whole episode
    recorded = read_transitions(run / FOLDER)
    assert len(recorded.files) == 1 and recorded.meta["seed"] == 3 + PLANNER_SEED_OFFSET
    assert recorded.meta["policy"] == "mpc"
    played = recorded.files[0].stat().st_mtime_ns
    again = loop.Trainer(config, run, resume=True)  # no checkpoint yet: starts at step 0
    assert again.replay.transitions == 500
    assert recorded.files[0].stat().st_mtime_ns == played  # reused, not planned again
    shutil.rmtree(run / FOLDER)
    (run / f".{FOLDER}.tmp").mkdir()
    (run / f".{FOLDER}.tmp" / "episode_0000.npz").write_bytes(b"cut short")
    third = loop.Trainer(config, run, resume=True)
    assert third.replay.transitions == 500
    assert len(read_transitions(run / FOLDER).files) == 1
    assert not (run / f".{FOLDER}.tmp").exists()


def test_seed_replay_planner_is_refused_where_the_planner_cannot_play() -> None:
    for changes, message in (
        ({"device": "mqtt://127.0.0.1/pendulum-01"}, "plays on a twin"),
        ({"robot": "quadruped"}, "plans for the pendulum"),
        ({"seed_replay": "planner:many"}, "a positive number of episodes"),
    ):
        config = tiny(Path(), **{"seed_replay": "planner", **changes})
        with pytest.raises(ValueError, match=message):
            config.validate()


def test_the_pendulum_s_td3_family_starts_from_the_planner_on_the_plain_twin() -> None:
    """The default (issue #26): ``planner`` for the pendulum's TD3 family on ``twin`` from
    100k steps on; an empty replay for other devices, short runs, other families, other
    robots, and when asked (``none``)."""
    import dataclasses

    def resolved(**changes: object) -> str | None:
        base = TrainConfig(robot="pendulum", algo="r-td3", steps=200_000)
        return dataclasses.replace(base, **changes).resolved().seed_replay  # type: ignore[arg-type]

    assert resolved() == "planner" and resolved(algo="td3") == "planner"
    assert resolved(device="twin://hardware") == "none"
    assert resolved(steps=99_999) == "none"
    assert resolved(algo="sac") == "none"
    assert resolved(robot="quadruped") == "none"
    assert resolved(seed_replay="none") == "none"


def test_a_run_recorded_before_the_default_resumes_with_an_empty_replay() -> None:
    """A config.json of 21 December says ``"seed_replay": null``: no seeding, then and on
    a resume or a ``--config`` re-run now, not the planner."""
    recorded = TrainConfig(robot="pendulum", algo="r-td3", steps=200_000).resolved()
    text = recorded.to_json().replace('"seed_replay": "planner"', '"seed_replay": null')
    assert '"seed_replay": null' in text
    again = TrainConfig.from_json(text)
    assert again.seed_replay == "none" and again.replay_seed() is None
