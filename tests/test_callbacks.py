"""Trainer callbacks (``robotkit.train.callbacks``), TensorBoard events, evaluation videos
and the progress display, on tiny budgets of the real twin."""

from __future__ import annotations

import dataclasses
import io
import math
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402

from robotkit.cli import main  # noqa: E402
from robotkit.cli.progress import ProgressDisplay  # noqa: E402
from robotkit.train import loop  # noqa: E402
from robotkit.train.callbacks import (  # noqa: E402
    Callback,
    CheckpointEvery,
    EpisodeEnd,
    Evaluation,
    EvalVideo,
    StopWhenSolved,
    TensorBoardLogger,
)
from robotkit.train.config import TrainConfig  # noqa: E402
from robotkit.train.rundir import RunDir  # noqa: E402


def tiny(**changes: object) -> TrainConfig:
    base = TrainConfig(
        algo="td3",
        steps=1_000,
        warmup_steps=100,
        batch_size=32,
        hidden=(32, 32),
        eval_interval=500,
        eval_episodes=1,
        checkpoint_interval=500,
        buffer_size=2_000,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


class Recorder(Callback):
    """Counts what the trainer calls, and stops at ``stop_at`` steps if given."""

    def __init__(self, stop_at: int | None = None) -> None:
        self.stop_at = stop_at
        self.started_at: int | None = None
        self.steps = 0
        self.episodes: list[EpisodeEnd] = []
        self.evaluations: list[Evaluation] = []
        self.ended: loop.TrainResult | None = None

    def on_start(self, trainer: loop.Trainer) -> None:
        self.started_at = trainer.step

    def on_step(self, trainer: loop.Trainer) -> bool | None:
        self.steps += 1
        return False if trainer.step == self.stop_at else None

    def on_episode(self, trainer: loop.Trainer, episode: EpisodeEnd) -> bool | None:
        self.episodes.append(episode)
        return None

    def on_evaluation(self, trainer: loop.Trainer, evaluation: Evaluation) -> bool | None:
        self.evaluations.append(evaluation)
        return None

    def on_end(self, trainer: loop.Trainer, result: loop.TrainResult) -> None:
        self.ended = result


def test_hooks_see_every_step_episode_and_evaluation(tmp_path: Path) -> None:
    recorder = Recorder()
    result = loop.train(tiny(), tmp_path / "run", callbacks=[recorder])
    assert recorder.started_at == 0 and recorder.steps == 1_000
    rows = RunDir.open(tmp_path / "run").read_metrics()
    episode_rows = [r for r in rows if not math.isnan(r["episode_return"])]
    assert [e.episode_return for e in recorder.episodes] == pytest.approx(
        [r["episode_return"] for r in episode_rows], rel=1e-5
    )
    assert [e.step for e in recorder.evaluations] == [500, 1_000]
    assert recorder.evaluations[0].best and recorder.evaluations[0].returns
    assert recorder.evaluations[0].mean == pytest.approx(result.evaluations[0][1])
    assert recorder.episodes[-1].losses  # after warm-up the update rule reports its losses
    assert recorder.ended == result and result.stopped_by is None


def test_a_callback_stops_the_run_and_it_resumes_to_the_end(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    recorder = Recorder(stop_at=620)  # mid-episode, between checkpoints
    result = loop.train(tiny(), run_dir, callbacks=[recorder])
    assert (result.stopped_by, result.steps) == ("Recorder", 620)
    run = RunDir.open(run_dir)
    assert run.checkpoint_path().name == "step_000000620"  # saved at the stop
    assert recorder.ended is not None and recorder.ended.steps == 620
    rows_before = run.read_metrics()

    again = Recorder()
    resumed = loop.train(tiny(), run_dir, resume=True, callbacks=[again])
    assert again.started_at == 620 and resumed.steps == 1_000
    assert resumed.stopped_by is None
    rows_after = RunDir.open(run_dir).read_metrics()
    assert rows_after[: len(rows_before)] == rows_before  # nothing recorded was lost
    assert [e.step for e in again.evaluations] == [1_000]


def test_stop_when_solved_stops_at_the_first_evaluation_that_reaches_it(tmp_path: Path) -> None:
    stop = StopWhenSolved(threshold=-1e9)  # any evaluation reaches it
    result = loop.train(tiny(), tmp_path / "run", callbacks=[stop])
    assert (result.stopped_by, result.steps, stop.solved_at) == ("StopWhenSolved", 500, 500)
    assert RunDir.open(tmp_path / "run").checkpoint_path().name == "step_000000500"


def test_stop_when_solved_takes_the_robots_solved_return(tmp_path: Path) -> None:
    stop = StopWhenSolved()
    loop.train(tiny(steps=500), tmp_path / "run", callbacks=[stop])
    assert stop.threshold == -200.0 and stop.solved_at is None  # 500 steps solve nothing


def test_stop_when_solved_on_a_robot_without_a_solved_return_is_an_error(
    tmp_path: Path,
) -> None:
    with pytest.raises(ValueError, match="quadruped defines no solved return"):
        loop.train(tiny(robot="quadruped"), tmp_path / "run", callbacks=[StopWhenSolved()])
    assert not (tmp_path / "run").exists()  # a run that never started leaves nothing


def test_checkpoint_every_adds_checkpoints_between_the_runs_own(tmp_path: Path) -> None:
    extra = CheckpointEvery(steps=200)
    loop.train(tiny(steps=600, checkpoint_interval=1_000), tmp_path / "run", callbacks=[extra])
    assert extra.saved == [200, 400, 600]
    assert RunDir.open(tmp_path / "run").checkpoint_path().name == "step_000000600"
    with pytest.raises(ValueError, match="needs steps, seconds or both"):
        CheckpointEvery()


def test_tensorboard_events_load_in_tensorboards_reader(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logger = TensorBoardLogger(tmp_path / "tb")
    result = loop.train(tiny(), tmp_path / "run", callbacks=[logger])
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    expected = {
        "rollout/ep_rew_mean", "rollout/ep_len_mean", "eval/mean_reward", "eval/std_reward",
        "train/critic_loss", "train/actor_loss", "time/fps", "rollout/safety_trips",
    }  # fmt: skip
    assert expected <= tags
    evals = events.Scalars("eval/mean_reward")
    assert [e.step for e in evals] == [500, 1_000]
    assert [e.value for e in evals] == pytest.approx([m for _, m, _ in result.evaluations])
    assert [e.step for e in events.Scalars("rollout/ep_len_mean")] == [500, 1_000]


def test_tensorboard_without_its_package_says_what_to_install(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    with pytest.raises(ImportError, match=r"pip install 'robotkit\[tensorboard\]'"):
        TensorBoardLogger(Path("unused"))


def test_eval_video_replays_the_scored_episode(tmp_path: Path) -> None:
    video = EvalVideo(tmp_path / "videos", suffix=".gif", max_steps=5)
    loop.train(tiny(steps=500), tmp_path / "run", callbacks=[video])
    assert video.written == [tmp_path / "videos" / "eval_step_00000500.gif"]
    assert video.written[0].read_bytes()[:6] == b"GIF89a"


def test_a_rendered_episode_is_the_episode_an_evaluation_scores(tmp_path: Path) -> None:
    """Rendering changes nothing the episode computes: the video shows what was scored."""
    loop.train(tiny(steps=500), tmp_path / "run")
    run = RunDir.open(tmp_path / "run")
    policy = run.load_policy()
    plain, rendered = loop.make_env(run.config), loop.make_env(run.config, "rgb_array")
    try:
        frames: list[object] = []
        scored = loop.run_episode(policy, plain, seed=7, max_steps=40)
        shown = loop.run_episode(policy, rendered, seed=7, frames=frames, max_steps=40)  # type: ignore[arg-type]
    finally:
        plain.close()
        rendered.close()
    assert shown == scored and len(frames) == 40


@pytest.mark.slow  # two evaluations rendered to video: 1-2.5 min
def test_train_cli_flags_reach_the_callbacks(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    run_dir = tmp_path / "run"
    args = ["train", "pendulum", "--algo", "td3", "--steps", "600", "--warmup-steps", "100",
            "--batch-size", "32", "--hidden", "32,32", "--eval-interval", "300",
            "--eval-episodes", "1", "--run-dir", str(run_dir), "--quiet",
            "--tensorboard", "--eval-video"]  # fmt: skip
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (run_dir / "videos").iterdir()) == [
        "eval_step_00000300.mp4",
        "eval_step_00000600.mp4",
    ]
    assert list((run_dir / "tensorboard").glob("events.out.tfevents.*"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["quadruped", "--stop-when-solved"], "quadruped defines no solved return"),
        (["pendulum", "--eval-video", "--device", "mqtt://127.0.0.1:1"], "renders the twin"),
    ],
)
def test_train_cli_callback_flag_errors(tmp_path: Path, args: list[str], message: str) -> None:
    run_dir = tmp_path / "run"
    result = CliRunner().invoke(main, ["train", *args, "--run-dir", str(run_dir), "--quiet"])
    assert result.exit_code != 0 and message in result.output
    assert "Traceback" not in result.output and not run_dir.exists()


def test_the_bar_on_a_terminal_shows_percent_eta_and_the_figures() -> None:
    stream = io.StringIO()
    display = ProgressDisplay(stream, terminal=True)
    display(loop.Progress(500, 2_000, -812.5, math.nan, 120.0))
    display(loop.Progress(1_000, 2_000, -700.0, -650.25, 130.0))
    display.close()
    text = stream.getvalue()
    assert "50%" in text and "1000/2000" in text and "<" in text  # elapsed<remaining
    assert "130 steps/s" in text and "last return -700.0" in text and "last eval -650.2" in text


def test_a_log_file_gets_one_plain_line_per_interval_and_the_last() -> None:
    stream = io.StringIO()
    display = ProgressDisplay(stream, terminal=False)
    for step in (50, 100, 150, 200):
        display(loop.Progress(step, 200, -1.0, math.nan, 99.0))
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert lines == [
        "step 50/200 (25%)  99 steps/s  last return -1.0  last eval —",
        "step 200/200 (100%)  99 steps/s  last return -1.0  last eval —",
    ]
