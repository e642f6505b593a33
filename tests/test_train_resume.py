"""Kill a real ``robotkit train`` process with SIGKILL after a checkpoint; ``--resume``."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")

from robotkit.train.rundir import RunDir

ARGS = [
    "--algo", "r-td3", "--warmup-steps", "100", "--batch-size", "32", "--hidden", "32,32",
    "--encoder-hidden", "32", "--eval-interval", "200", "--eval-episodes", "1",
    "--checkpoint-interval", "200", "--buffer-size", "5000", "--seed-replay", "none", "--quiet",
]  # fmt: skip
"""Long runs stopped part way: no planner episodes first (a 100k-step run on the twin would
play them), so a stop lands in the training loop."""


def robotkit(*args: str) -> list[str]:
    return [sys.executable, "-m", "robotkit", "train", "pendulum", *args]


def test_resume_after_kill_minus_nine(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    log = tmp_path / "stderr.txt"
    with log.open("w") as stderr:
        process = subprocess.Popen(
            robotkit(*ARGS, "--steps", "100000", "--run-dir", str(run_dir)),
            stdout=subprocess.DEVNULL,
            stderr=stderr,
        )
    latest = run_dir / "checkpoints" / "latest"
    deadline = time.monotonic() + 120
    try:
        while not latest.exists():
            assert process.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "no checkpoint within 120 s"
            time.sleep(0.05)
        time.sleep(0.3)  # kill somewhere past the checkpoint, maybe inside the next one
    finally:
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
    run = RunDir.open(run_dir)
    killed_at = int(run.checkpoint_path().name.split("_")[1])
    assert killed_at >= 200 and killed_at % 200 == 0

    total = killed_at + 400
    done = subprocess.run(
        robotkit("--run-dir", str(run_dir), "--resume", "--steps", str(total), "--quiet"),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert f"{total:,} steps" in done.stdout
    rows = RunDir.open(run_dir).read_metrics()
    steps = [r["steps"] for r in rows]
    assert steps == sorted(steps)
    evals = [(r["steps"], r["eval_mean"]) for r in rows if not math.isnan(r["eval_mean"])]
    eval_steps = [s for s, _ in evals]
    # one evaluation per interval, none lost or doubled by the kill
    assert eval_steps == list(range(200, total + 1, 200))
    assert all(math.isfinite(v) for _, v in evals)
    assert RunDir.open(run_dir).checkpoint_path().name == f"step_{total:09d}"
    assert not any(p.name.startswith(".tmp") for p in (run_dir / "checkpoints").iterdir())


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_save_a_checkpoint_where_training_stopped(
    tmp_path: Path, sig: signal.Signals
) -> None:
    run_dir = tmp_path / "run"
    process = subprocess.Popen(
        # a checkpoint interval far beyond the run: only the stop can write one
        robotkit(
            *ARGS[:-1],
            "--checkpoint-interval",
            "90000",
            "--steps",
            "100000",
            "--run-dir",
            str(run_dir),
        ),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        # what a shell does to a background job: SIGINT ignored, which train undoes
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    metrics = run_dir / "metrics.csv"
    deadline = time.monotonic() + 120
    while not (metrics.exists() and metrics.read_text().count("\n") >= 2):
        assert process.poll() is None, process.stderr.read() if process.stderr else ""
        assert time.monotonic() < deadline, "no metrics row (the eval at 200) within 120 s"
        time.sleep(0.05)
    process.send_signal(sig)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 128 + sig.value, stderr  # 143 for SIGTERM, 130 for SIGINT
    assert "checkpoint saved; resume with: robotkit train pendulum" in stderr
    stopped_at = int(RunDir.open(run_dir).checkpoint_path().name.split("_")[1])
    assert stopped_at >= 200  # past the first evaluation, long before any periodic one


def test_progress_into_a_log_file_is_plain_lines(tmp_path: Path) -> None:
    """stderr not a terminal (nohup, a CI log): whole lines, no carriage returns."""
    log = tmp_path / "train.log"
    with log.open("w") as stderr:
        done = subprocess.run(
            robotkit(*ARGS[:-1], "--steps", "600", "--run-dir", str(tmp_path / "run")),
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            timeout=300,
            check=False,
        )
    text = log.read_text()
    assert done.returncode == 0, text
    assert "\r" not in text
    lines = text.splitlines()
    assert lines[0].startswith("training pendulum r-td3 in")
    assert lines[-1].startswith("step 600/600")


def test_a_run_too_short_to_record_anything_says_so_at_start(tmp_path: Path) -> None:
    done = subprocess.run(
        robotkit(
            *ARGS[:-1],
            "--steps",
            "300",
            "--eval-interval",
            "1000",
            "--run-dir",
            str(tmp_path / "run"),
        ),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert lines[1].startswith("warning: 300 steps is less than one 500-step episode")
    assert "no evaluation, and no best policy, will be recorded" in lines[2]
