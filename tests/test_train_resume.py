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
    "--checkpoint-interval", "200", "--buffer-size", "5000", "--quiet",
]  # fmt: skip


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
