"""``robotkit sweep``: trials as Ray tasks (or one after another), resumable, retried once."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")

from click.testing import CliRunner

from robotkit.cli import main
from robotkit.train import loop
from robotkit.train.config import TrainConfig
from robotkit.train.rundir import RunDir
from robotkit.train.sweep import (
    SweepSpec,
    parse_axis,
    parse_option,
    parse_seeds,
    run_sweep,
    trained_steps,
)

TINY = ["--option", "warmup-steps=100", "--option", "eval-interval=300", "--option",
        "eval-episodes=1", "--option", "hidden=32,32", "--option", "batch-size=32"]  # fmt: skip


def sweep(out: Path, *args: str) -> tuple[int, str]:
    done = CliRunner().invoke(
        main, ["sweep", "--robot", "pendulum", *TINY, "--out", str(out), *args]
    )
    return done.exit_code, done.output


def test_two_algorithms_by_two_seeds_complete_on_a_local_ray(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    code, output = sweep(
        tmp_path / "s", "--algo", "td3", "--algo", "r-td3", "--seeds", "0-1", "--steps", "300",
        "--cpus", "2",
    )  # fmt: skip
    assert code == 0, output
    assert "trials on Ray" in output and "4/4 trials finished" in output
    names = sorted(p.name for p in (tmp_path / "s").iterdir() if p.is_dir())
    assert names == [f"pendulum-{a}-seed{s}" for a in ("r-td3", "td3") for s in (0, 1)]
    for name in names:
        assert RunDir.open(tmp_path / "s" / name).read_metrics()[-1]["steps"] == 300
    assert (
        "| pendulum (twin) | r-td3 h128 | 2 |" in output
        and "| pendulum (twin) | td3 | 2 |" in output
    )
    results = json.loads((tmp_path / "s" / "results.json").read_text())
    assert [r["status"] for r in results] == ["done"] * 4


def test_a_rerun_skips_finished_trials_and_resumes_interrupted_ones(tmp_path: Path) -> None:
    out = tmp_path / "s"
    code, output = sweep(out, "--algo", "td3", "--seeds", "0", "--steps", "300", "--no-ray")
    assert code == 0, output
    assert "--no-ray: the 1 trials run one after another" in output
    before = RunDir.open(out / "pendulum-td3-seed0").read_metrics()
    code, output = sweep(out, "--algo", "td3", "--seeds", "0", "--steps", "300", "--no-ray")
    assert code == 0 and "pendulum-td3-seed0: already trained" in output
    code, output = sweep(out, "--algo", "td3", "--seeds", "0", "--steps", "600", "--no-ray")
    assert code != 0 and "holds another sweep" in output  # the budget is part of the sweep
    spec = SweepSpec(("pendulum",), ("td3",), (0,), 300, dict(o.split("=") for o in TINY[1::2]))
    resumed = SweepSpec(spec.robots, spec.algos, spec.seeds, 600, spec.options)
    (out / "sweep.json").unlink()  # the same trials, a longer budget: they resume
    run_sweep(resumed, out, use_ray=False, progress=lambda line: None)
    after = RunDir.open(out / "pendulum-td3-seed0").read_metrics()
    assert after[: len(before)] == before and after[-1]["steps"] == 600


def test_a_failing_trial_is_retried_once_then_reported(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # seeding from a folder that is no run passes every check and fails at the trial's start
    monkeypatch.chdir(tmp_path)
    loop.train(
        TrainConfig(algo="td3", steps=300, warmup_steps=100, batch_size=32, hidden=(32, 32),
                    eval_interval=300, eval_episodes=1, buffer_size=1_000),
        tmp_path / "src",
    )  # fmt: skip
    (tmp_path / "norun").mkdir()
    code, output = sweep(
        tmp_path / "s", "--algo", "td3", "--steps", "300", "--no-ray",
        "--set", "seed-replay=norun,src",
    )  # fmt: skip
    assert code != 0, output
    assert "seed-replaynorun-seed0: failed after 2 attempts: Error: norun is not a robotkit" in (
        output
    )
    assert "1 trial(s) failed twice" in output
    assert "seed-replaysrc-seed0: trained" in output  # the others still ran
    assert "sweep: 1/2 trials finished, 1 failed, 300/600 steps (50%)" in output
    assert "| pendulum (twin) | td3 | 1 |" in output  # the finished one is reported


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algo", "td33"], "Invalid value for '--algo': 'td33' is not one of"),
        (["--set", "grad-clp=0.1,none"], "No such option '--grad-clp'"),
        (["--set", "learning-rate=-1,3e-4"], "Invalid value for '--learning-rate'"),
        (["--option", "hidden=32,x"], "expected comma-separated widths"),
    ],
)
def test_a_misspelt_trial_is_refused_before_any_starts(
    tmp_path: Path, args: list[str], message: str
) -> None:
    code, output = sweep(tmp_path / "s", "--steps", "300", "--no-ray", *args)
    assert code == 1, output
    assert output.startswith("Error: trial pendulum-"), output
    assert message in output and "no trial was started" in output
    assert len(output.strip().splitlines()) == 1, output
    assert not (tmp_path / "s").exists()  # no sweep.json, no results.json


@pytest.mark.slow  # a sweep process and its trial, each importing torch: about 20 s
def test_ctrl_c_in_a_sweep_without_ray_keeps_the_running_trial(tmp_path: Path) -> None:
    out = tmp_path / "s"
    command = [
        sys.executable, "-m", "robotkit", "sweep", "--robot", "pendulum", "--algo", "td3",
        *TINY, "--option", "checkpoint-interval=100000", "--option", "seed-replay=none",
        "--steps", "100000", "--no-ray",
        "--out", str(out),
    ]  # fmt: skip
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    metrics = out / "pendulum-td3-seed0" / "metrics.csv"
    deadline = time.monotonic() + 120
    while not (metrics.exists() and metrics.read_text().count("\n") >= 3):
        assert process.poll() is None, process.stderr.read() if process.stderr else ""
        assert time.monotonic() < deadline, "the trial recorded no episode within 120 s"
        time.sleep(0.1)
    process.send_signal(signal.SIGINT)  # a Ctrl-C reaches the sweep only; it tells the trial
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "interrupted; the running trial saved a checkpoint" in stderr
    assert trained_steps(out / "pendulum-td3-seed0") >= 500  # at least one episode kept


def test_without_ray_the_sweep_says_it_runs_trials_in_turn(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)
    lines: list[str] = []
    spec = SweepSpec(("pendulum",), ("td3",), (0,), 300, dict(o.split("=") for o in TINY[1::2]))
    run_sweep(spec, tmp_path / "s", progress=lines.append)
    assert "Ray is not installed (pip install 'robotkit[sweep]')" in lines[0]


def test_a_toml_file_describes_a_sweep(tmp_path: Path) -> None:
    config = tmp_path / "sweep.toml"
    config.write_text(
        'robots = ["pendulum"]\nalgos = ["td3", "sac"]\nseeds = "0-2"\nsteps = 800\n'
        '[options]\nwarmup-steps = 100\n[axes]\ngrad-clip = ["0.1", "none"]\n'
    )
    spec = SweepSpec.from_toml(config)
    trials = spec.trials()
    assert len(trials) == 2 * 3 * 2 and spec.options == {"warmup-steps": "100"}
    assert trials[0].name == "pendulum-td3-grad-clip0.1-seed0"
    assert trials[0].command(Path("r"), resume=False)[-4:] == [
        "--warmup-steps", "100", "--grad-clip", "0.1",
    ]  # fmt: skip
    config.write_text("robot = ['pendulum']\n")
    with pytest.raises(ValueError, match="unknown keys robot"):
        SweepSpec.from_toml(config)


def test_bad_sweep_arguments_are_one_line_errors() -> None:
    assert parse_seeds("0-2,5") == (0, 1, 2, 5)
    assert parse_axis("--grad-clip=0.1,none") == ("grad-clip", ("0.1", "none"))
    assert parse_option("hidden=64,64") == ("hidden", "64,64")
    with pytest.raises(ValueError, match="seeds must look like"):
        parse_seeds("a-b")
    with pytest.raises(ValueError, match="an axis is OPTION=V1,V2"):
        parse_axis("grad-clip")
    with pytest.raises(ValueError, match="both a fixed option and an axis"):
        SweepSpec(("pendulum",), ("td3",), (0,), 10, {"grad-clip": "0"}, {"grad-clip": ("1",)})
    with pytest.raises(ValueError, match="seed are the sweep's own"):
        SweepSpec(("pendulum",), ("td3",), (0,), 10, {"seed": "3"})


def test_the_same_sweep_runs_on_a_ray_head_started_on_loopback(tmp_path: Path) -> None:
    """``ray start --head`` on a free loopback port (foreground, stopped by PID), joined with
    --address as a cluster would be."""
    pytest.importorskip("ray")
    import os
    import shutil
    import signal
    import socket
    import subprocess
    import tempfile
    import time

    ray_cli = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    # a short folder: Ray's sockets live under it, and a socket path has at most 107 bytes
    temp_dir = tempfile.mkdtemp(prefix="rk-ray-", dir="/tmp")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    head = subprocess.Popen(
        [ray_cli, "start", "--head", "--block", f"--port={port}", "--node-ip-address=127.0.0.1",
         "--num-cpus=2", "--include-dashboard=false", f"--temp-dir={temp_dir}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "RAY_worker_niceness": "0"}, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with socket.socket() as client:
                if client.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        code, output = sweep(
            tmp_path / "s", "--algo", "td3", "--seeds", "0-1", "--steps", "300",
            "--address", f"127.0.0.1:{port}",
        )  # fmt: skip
        assert code == 0, output
        assert "2 trials on Ray (2 CPUs)" in output and "2/2 trials finished" in output
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        head.wait(timeout=60)
        shutil.rmtree(temp_dir, ignore_errors=True)
