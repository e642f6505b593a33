"""Run folders that can always be resumed or restarted, and checkpoints read back with
care: an interrupted or failed start leaves nothing in the way, ``--resume`` starts a run
that has no checkpoint, and a missing or damaged checkpoint file (truncated, flipped, empty)
is named in one line while the previous intact checkpoint takes over."""

from __future__ import annotations

import dataclasses
import json
import shutil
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
from robotkit.train.rundir import METRIC_FIELDS, RunDir, check_checkpoint

FAULT_COLUMNS = ("device_faults", "downtime_s", "interrupted_steps")

TINY = [
    "--algo", "td3", "--warmup-steps", "100", "--batch-size", "32", "--hidden", "16,16",
    "--eval-interval", "100", "--eval-episodes", "1", "--checkpoint-interval", "100",
    "--buffer-size", "2000",
]  # fmt: skip


def tiny(**changes: object) -> TrainConfig:
    base = TrainConfig(
        algo="td3",
        steps=300,
        warmup_steps=100,
        batch_size=32,
        hidden=(16, 16),
        eval_interval=100,
        eval_episodes=1,
        checkpoint_interval=100,
        buffer_size=2_000,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 300-step td3 run: checkpoints at 200 and 300 kept, the best policy beside them."""
    run_dir = tmp_path_factory.mktemp("finished") / "run"
    loop.train(tiny(), run_dir)
    return run_dir


@pytest.fixture
def run_copy(finished: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(finished, copy)
    return copy


def invoke(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(main, list(args))
    assert "Traceback" not in result.output
    return result.exit_code, result.output


def resume(run_dir: Path, steps: int = 400) -> tuple[int, str]:
    return invoke(
        "train", "pendulum", *TINY, "--steps", str(steps), "--run-dir", str(run_dir), "--resume"
    )


# -- making a run folder -------------------------------------------------------------------


def test_the_newest_two_checkpoints_are_kept(finished: Path) -> None:
    names = sorted(p.name for p in (finished / "checkpoints").iterdir() if p.is_dir())
    assert names[-2:] == ["step_000000200", "step_000000300"]
    assert len([n for n in names if n.startswith("step_")]) == 2
    assert [n for n in names if n.startswith("best_step_")]  # one best, beside them
    assert not [p for p in finished.parent.iterdir() if p.name.startswith(".run.creating")]


def test_a_failed_seed_replay_leaves_no_run_folder(finished: Path, tmp_path: Path) -> None:
    # a td3 run has no GRU encoder for an r-td3 run to adopt: set-up fails
    code, output = invoke(
        "train", "pendulum", *TINY[2:], "--algo", "r-td3", "--steps", "300",
        "--seed-replay", str(finished), "--run-dir", str(tmp_path / "new"),
    )  # fmt: skip
    assert code == 1
    assert "has no GRU encoder to share" in output
    assert not (tmp_path / "new").exists()
    assert not list(tmp_path.glob(".new.creating-*"))


@pytest.mark.slow  # two processes that import torch: about 10 s
def test_ctrl_c_during_start_up_leaves_a_run_that_the_same_command_continues(
    tmp_path: Path,
) -> None:
    run_dir = tmp_path / "run"
    command = [
        sys.executable, "-m", "robotkit", "train", "pendulum", *TINY, "--steps", "300",
        "--run-dir", str(run_dir), "--quiet",
    ]  # fmt: skip
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not run_dir.exists():  # the folder appears whole, then set-up goes on
        assert process.poll() is None, process.stderr.read() if process.stderr else ""
        assert time.monotonic() < deadline
        time.sleep(0.002)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert len(stderr.strip().splitlines()) == 1, stderr
    assert "Traceback" not in stderr and "Aborted" not in stderr
    if run_dir.exists():  # stopped in the loop or after set-up: a checkpoint or none
        again = subprocess.run([*command, "--resume"], capture_output=True, text=True, check=False)
    else:
        again = subprocess.run(command, capture_output=True, text=True, check=False)
    assert again.returncode == 0, again.stderr
    assert RunDir.open(run_dir).checkpoint_path().name == "step_000000300"


def test_resume_starts_a_run_that_stopped_before_its_first_checkpoint(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    RunDir.create(run_dir, tiny().resolved())  # what a kill -9 during set-up leaves
    code, output = invoke("train", "pendulum", *TINY, "--steps", "300", "--run-dir", str(run_dir))
    assert code == 1 and "already holds a run; pass --resume to continue it (or to start" in output
    code, output = resume(run_dir, 300)
    assert code == 0, output
    assert "has no checkpoint yet: starting it from step 0" in output
    assert RunDir.open(run_dir).checkpoint_path().name == "step_000000300"


# -- reading checkpoints back --------------------------------------------------------------


def test_a_dangling_latest_falls_back_to_the_newest_intact_step(run_copy: Path) -> None:
    (run_copy / "checkpoints" / "latest").write_text("step_000000400\n")
    code, output = resume(run_copy)
    assert code == 0, output
    assert "latest names step_000000400, which is missing; falling back to step_000000300" in (
        output
    )
    assert "400 steps" in output


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    for at in range(middle, min(middle + 64, len(data))):
        data[at] ^= 0xFF
    path.write_bytes(bytes(data))


def empty(path: Path) -> None:
    path.write_bytes(b"")


DAMAGE = {"truncated": truncate, "flipped": flip, "empty": empty}


@pytest.mark.parametrize(
    ("name", "damage"),
    [
        ("policy.pt", "truncated"),
        ("agent.pt", "flipped"),
        ("agent.pt", "empty"),
        ("state.json", "truncated"),
        ("replay/features.npy", "truncated"),
        ("replay/ring.npy", "flipped"),
    ],
)  # every file, every kind of damage, each resumed from the previous checkpoint
def test_a_damaged_checkpoint_file_is_named_and_the_previous_checkpoint_resumes(
    run_copy: Path, name: str, damage: str
) -> None:
    damaged = run_copy / "checkpoints" / "step_000000300" / name
    DAMAGE[damage](damaged)
    with pytest.raises(ValueError, match=str(damaged).replace("/", "\\/")):
        check_checkpoint(damaged.parent if "/" not in name else damaged.parent.parent)
    code, output = resume(run_copy)
    assert code == 0, output
    line = next(line for line in output.splitlines() if "falling back" in line)
    assert str(damaged) in line and line.endswith("falling back to step_000000200")
    rows = RunDir.open(run_copy).read_metrics()
    assert max(r["steps"] for r in rows) == 400  # rows past 200 dropped, then 200 more steps


def test_eval_and_export_fall_back_from_a_truncated_policy_and_say_so(
    run_copy: Path, tmp_path: Path
) -> None:
    truncate(run_copy / "checkpoints" / "step_000000300" / "policy.pt")
    code, output = invoke("eval", str(run_copy), "--episodes", "1")
    assert code == 0, output
    code, output = invoke("export", str(run_copy), "-o", str(tmp_path / "p.onnx"))
    assert code == 0, output
    from robotkit.runtime import OnnxPolicy

    assert OnnxPolicy(tmp_path / "p.onnx").metadata["source_run"] == "run/step_000000200"


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_every_checkpoint_damaged_is_one_line_naming_the_file(
    run_copy: Path, tmp_path: Path, damage: str
) -> None:
    for step in (200, 300):
        DAMAGE[damage](run_copy / "checkpoints" / f"step_{step:09d}" / "policy.pt")
    newest = run_copy / "checkpoints" / "step_000000300" / "policy.pt"
    quiet = ["--resume", "--quiet"]  # no banner before the error line
    for args in (
        ["eval", str(run_copy), "--episodes", "1"],
        ["export", str(run_copy), "-o", str(tmp_path / "p.onnx")],
        ["train", "pendulum", *TINY, "--steps", "400", "--run-dir", str(run_copy), *quiet],
    ):
        code, output = invoke(*args)
        assert code == 1, output
        assert output.startswith(f"Error: {newest} is "), output
        assert "no earlier checkpoint is intact" in output
        assert len(output.strip().splitlines()) == 1, output


def test_a_damaged_best_policy_is_named(run_copy: Path) -> None:
    best = RunDir.open(run_copy).checkpoint_path("best")
    flip(best / "policy.pt")
    code, output = invoke("eval", str(run_copy), "--checkpoint", "best", "--episodes", "1")
    assert code == 1
    assert f"{best / 'policy.pt'} is damaged or cut short" in output


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_run_config_is_named(run_copy: Path, damage: str) -> None:
    DAMAGE[damage](run_copy / "config.json")
    code, output = invoke("eval", str(run_copy), "--episodes", "1")
    assert code == 1
    assert f"Error: {run_copy / 'config.json'} is " in output
    assert len(output.strip().splitlines()) == 1


def test_a_checkpoint_records_its_files_digests(finished: Path) -> None:
    state = json.loads((finished / "checkpoints" / "step_000000300" / "state.json").read_text())
    assert set(state["files"]) >= {"policy.pt", "agent.pt", "replay/features.npy"}
    assert all(digest.startswith("sha256:") for digest in state["files"].values())


def test_the_quadruped_s_eval_prints_the_distance_walked(tmp_path: Path) -> None:
    from robotkit.agents.policy import build_policy

    config = TrainConfig(robot="quadruped", algo="td3", hidden=(16, 16)).resolved()
    run = RunDir.create(tmp_path / "quad", config)
    policy = build_policy(config, run_name=run.name)
    run.save_checkpoint(10, policy, {}, {"step": 10}, lambda folder: folder.mkdir())
    code, output = invoke("eval", str(tmp_path / "quad"), "--episodes", "2")
    assert code == 0, output
    lines = output.splitlines()
    assert lines[0].startswith("episode 0: return") and " m" in lines[0]
    assert "  distance " in lines[1]
    assert lines[-1].startswith("mean distance ") and lines[-1].endswith(" m per episode")


@pytest.mark.parametrize("damage", ["truncated", "empty"])
def test_seeding_from_a_damaged_replay_names_it_and_leaves_no_run(
    run_copy: Path, tmp_path: Path, damage: str
) -> None:
    for step in (200, 300):
        DAMAGE[damage](run_copy / "checkpoints" / f"step_{step:09d}" / "replay" / "features.npy")
    code, output = invoke(
        "train", "pendulum", *TINY, "--steps", "300", "--seed-replay", str(run_copy),
        "--run-dir", str(tmp_path / "new"), "--quiet",
    )  # fmt: skip
    assert code == 1
    assert f"Error: {run_copy / 'checkpoints' / 'step_000000300' / 'replay' / 'features.npy'}" in (
        output
    )
    assert not (tmp_path / "new").exists()


def test_a_run_from_before_the_fault_columns_resumes_with_its_rows(run_copy: Path) -> None:
    """A metrics.csv written before device_faults/downtime_s/interrupted_steps existed:
    the resume rewrites it under today's header and keeps its rows' values."""
    path = run_copy / "metrics.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    old = [i for i, name in enumerate(header) if name not in FAULT_COLUMNS]
    path.write_text("".join(",".join(line.split(",")[i] for i in old) + "\n" for line in lines))
    before = [row["eval_mean"] for row in RunDir.open(run_copy).read_metrics()]
    code, output = resume(run_copy)
    assert code == 0, output
    rows = RunDir.open(run_copy).read_metrics()
    assert path.read_text().splitlines()[0].split(",") == list(METRIC_FIELDS)
    assert [row["eval_mean"] for row in rows][: len(before)] == pytest.approx(before, nan_ok=True)
    assert rows[-1]["steps"] == 400


def test_a_resume_drops_the_faults_a_cut_off_session_logged_past_its_checkpoint(
    run_copy: Path,
) -> None:
    """faults.csv goes back to the checkpoint with metrics.csv, so the resumed run's count
    of faults ridden through is that of the state it resumes (a half-written row goes too)."""
    from robotkit.train.link import DeviceLink

    (run_copy / "faults.csv").write_text(
        "steps,time_s,downtime_s,tries,outcome,error\n"
        "150,1.0,2.5,1,resumed,no observation for 0.5 s\n"
        "350,9.0,4.0,2,resumed,no observation for 0.5 s\n"
        "360,9.5,1.0"
    )
    code, output = resume(run_copy)
    assert code == 0, output
    lines = (run_copy / "faults.csv").read_text().splitlines()
    assert lines == [
        "steps,time_s,downtime_s,tries,outcome,error",
        "150,1.0,2.5,1,resumed,no observation for 0.5 s",
    ]
    link = DeviceLink(lambda: None, 1.0, run_copy / "faults.csv")  # type: ignore[arg-type,return-value]
    assert (link.faults, link.downtime_s) == (1, 2.5)
