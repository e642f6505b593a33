"""``robotkit tune``: an Optuna study of real ``robotkit train`` trials."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

pytest.importorskip("torch")
optuna = pytest.importorskip("optuna")

from robotkit.cli import main  # noqa: E402
from robotkit.train.rundir import RunDir  # noqa: E402
from robotkit.train.tune import Param, trial_value  # noqa: E402

TINY = [
    "--option", "warmup-steps=100", "--option", "batch-size=32", "--option", "hidden=16,16",
    "--option", "eval-interval=200", "--option", "eval-episodes=1",
]  # fmt: skip


def tune(out: Path, *more: str, steps: int = 600) -> tuple[int, str]:
    done = CliRunner().invoke(
        main,
        ["tune", "pendulum", "--algo", "td3", "--steps", str(steps), "--param",
         "learning-rate=log:1e-4:1e-3", *TINY, "--out", str(out), *more],
    )  # fmt: skip
    assert "Traceback" not in done.output
    return done.exit_code, done.output


def runs(out: Path) -> list[Path]:
    """The trials' run directories (each has its stderr log beside it)."""
    return sorted(path for path in out.glob("trial-*") if path.is_dir())


def study(out: Path) -> optuna.Study:
    return optuna.load_study(study_name="robotkit", storage=f"sqlite:///{out / 'study.db'}")


def test_each_trial_is_a_run_with_its_settings_and_its_last_evaluations_as_value(
    tmp_path: Path,
) -> None:
    code, output = tune(tmp_path / "study", "--trials", "2")
    assert code == 0, output
    trials = study(tmp_path / "study").trials
    assert [trial.state.name for trial in trials] == ["COMPLETE", "COMPLETE"]
    for trial in trials:
        run = RunDir.open(tmp_path / "study" / trial.user_attrs["run_dir"])
        assert run.config.learning_rate == pytest.approx(trial.params["learning-rate"], rel=1e-5)
        evaluations = [r["eval_mean"] for r in run.read_metrics() if not math.isnan(r["eval_mean"])]
        assert len(evaluations) == 3 and trial.value == pytest.approx(trial_value(evaluations))
        assert sorted(trial.intermediate_values) == [200, 400, 600]
    assert trials[0].user_attrs["run_dir"] != trials[1].user_attrs["run_dir"]
    assert "| trial | state | value |" in output and output.count("| complete |") == 2
    # the same command again: the study has its trials, nothing new is trained
    code, output = tune(tmp_path / "study", "--trials", "2")
    assert code == 0 and "has its 2 trials" in output
    assert [path.name for path in runs(tmp_path / "study")] == ["trial-0000", "trial-0001"]
    # other settings into the same folder: refused, the study as it was
    code, output = tune(tmp_path / "study", "--trials", "3", "--seed", "4")
    assert code != 0 and "holds a study of other settings (seed 0 there, 4 given)" in output
    assert len(study(tmp_path / "study").trials) == 2


@pytest.mark.slow  # about 10 s
def test_a_trial_below_the_threshold_is_stopped_with_its_checkpoint(tmp_path: Path) -> None:
    """Every pendulum return is negative: --prune-below 0 stops the trial at its first
    evaluation (step 200), by a Ctrl-C, so its run keeps a checkpoint to resume from. The
    trial is long (6,000 steps): a fast CPU ran a 600-step one to its end before the Ctrl-C."""
    code, output = tune(tmp_path / "study", "--trials", "1", "--prune-below", "0",
                        "--option", "checkpoint-interval=200", steps=6000)  # fmt: skip
    assert code == 0, output
    (trial,) = study(tmp_path / "study").trials
    assert trial.state.name == "PRUNED" and "pruned at step 200" in output
    run = RunDir.open(tmp_path / "study" / trial.user_attrs["run_dir"])
    assert 200 <= int(run.checkpoint_path().name.removeprefix("step_")) < 6000


def test_a_param_is_a_numeric_range_or_a_list_of_choices() -> None:
    assert Param.parse("learning-rate=log:1e-4:1e-3") == Param("learning-rate", "log", 1e-4, 1e-3)
    assert Param.parse("--tau=0.002:0.02") == Param("tau", "float", 0.002, 0.02)
    assert Param.parse("n-step=int:1:8") == Param("n-step", "int", 1, 8)
    device = Param.parse("device=twin,twin://randomized,twin://hardware")
    assert device.kind == "choice" and device.choices[1] == "twin://randomized"


@pytest.mark.parametrize(
    ("param", "message"),
    [
        ("learning-rate=log:0:1", "LOW > 0 for log"),
        ("learning-rate=1e-3", "give a fixed value as --option"),
        ("learning-rate=1e-3:x", "a range is LOW:HIGH"),
        ("steps=int:1:5", "steps is the tuner's own"),
        ("no-such-option=1,2", "No such option"),
        ("gamma=0.9:", "a range is LOW:HIGH"),
    ],
)
def test_a_bad_param_is_one_line_before_any_trial(tmp_path: Path, param: str, message: str) -> None:
    # tiny trials, should a bad --param ever pass the check
    done = CliRunner().invoke(
        main,
        ["tune", "pendulum", "--algo", "td3", "--trials", "1", "--steps", "200", *TINY,
         "--param", param, "--out", str(tmp_path / "study")],
    )  # fmt: skip
    assert done.exit_code != 0 and message in done.output and "Traceback" not in done.output
    assert not runs(tmp_path / "study")


@pytest.mark.slow  # about 30 s
def test_a_study_cut_short_by_ctrl_c_resumes_the_same_trial(tmp_path: Path) -> None:
    out = tmp_path / "study"
    command = [sys.executable, "-m", "robotkit", "tune", "pendulum", "--algo", "td3",
               "--steps", "2000", "--trials", "1", "--param", "learning-rate=log:1e-4:1e-3",
               *TINY, "--option", "checkpoint-interval=200", "--out", str(out)]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(out.glob("trial-*/checkpoints/latest")):
        assert time.monotonic() < deadline and process.poll() is None
        time.sleep(0.2)
    os.kill(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    (folder,) = runs(out)
    stopped_at = RunDir.open(folder).checkpoint_path().name
    code, output = tune(out, "--trials", "1", "--option", "checkpoint-interval=200", steps=2000)
    assert code == 0, output
    trials = study(out).trials
    assert [t.state.name for t in trials] == ["FAIL", "COMPLETE"]
    assert trials[1].params == trials[0].params and runs(out) == [folder]
    assert RunDir.open(folder).checkpoint_path().name >= stopped_at


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--option", "steps=5"], "steps: the tuner's own, not an --option"),
        (["--option", "eval-interval=5000"], "shorter than the evaluation interval (5,000)"),
    ],
)
def test_options_the_tuner_owns_or_trials_without_evaluations_are_refused(
    tmp_path: Path, arguments: list[str], message: str
) -> None:
    code, output = tune(tmp_path / "study", "--trials", "1", *arguments)
    assert code != 0 and message in output and not runs(tmp_path / "study")


@pytest.mark.slow  # about 40 s
def test_ctrl_c_with_two_jobs_stops_both_trials_at_their_checkpoints(tmp_path: Path) -> None:
    """The trials run in sessions of their own, on two threads: the tuner passes its Ctrl-C
    to both and returns when they have saved, not when they would have finished."""
    out = tmp_path / "study"
    command = [sys.executable, "-m", "robotkit", "tune", "pendulum", "--algo", "td3",
               "--steps", "20000", "--trials", "2", "--jobs", "2",
               "--param", "learning-rate=log:1e-4:1e-3", *TINY,
               "--option", "checkpoint-interval=200", "--out", str(out)]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while len(list(out.glob("trial-*/checkpoints/latest"))) < 2:
        assert time.monotonic() < deadline and process.poll() is None
        time.sleep(0.2)
    os.kill(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=120)  # 20k steps each would take minutes
    assert process.returncode == 130, stderr
    trials = study(out).trials
    assert [t.state.name for t in trials] == ["FAIL", "FAIL"]
    assert all(t.user_attrs.get("interrupted") for t in trials)
    for folder in runs(out):
        assert int(RunDir.open(folder).checkpoint_path().name.removeprefix("step_")) < 20_000
