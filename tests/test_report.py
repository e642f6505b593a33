"""``robotkit report``: the paper-form table and curves over run directories."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("torch")

from click.testing import CliRunner

from robotkit.cli import main
from robotkit.train import loop
from robotkit.train.callbacks import Callback
from robotkit.train.config import TrainConfig
from robotkit.train.report import markdown_table, plot_curves, report
from robotkit.train.rundir import RunDir

TINY = TrainConfig(
    algo="td3", steps=600, warmup_steps=100, batch_size=32, hidden=(16, 16), eval_interval=300,
    eval_episodes=1, checkpoint_interval=600, buffer_size=1_000,
)  # fmt: skip


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sweep")
    for seed in (0, 1):
        loop.train(dataclasses.replace(TINY, seed=seed), root / f"td3-seed{seed}")
    loop.train(dataclasses.replace(TINY, learning_rate=1e-3), root / "nested" / "td3-lr")
    return root


def test_seeds_of_one_setting_make_one_row_and_settings_split_rows(sweep: Path) -> None:
    rows = report([sweep])
    assert [(row.label, row.seeds) for row in rows] == [
        ("td3 (learning_rate=0.0003)", 2),
        ("td3 (learning_rate=0.001)", 1),
    ]
    finals = []
    for seed in (0, 1):
        metrics = RunDir.open(sweep / f"td3-seed{seed}").read_metrics()
        finals.append([r["eval_mean"] for r in metrics if not math.isnan(r["eval_mean"])][-1])
    mean, std = rows[0].mean_std("final")
    assert mean == pytest.approx(sum(finals) / 2) and std == pytest.approx(
        abs(finals[0] - finals[1]) / 2
    )
    assert rows[0].top_best(1) == max(rows[0].runs[0].best, rows[0].runs[1].best)
    assert rows[0].solved() == (0, rows[0].solved()[1])  # 600 steps solve nothing
    table = markdown_table(rows)
    assert (
        table.count("\n") == 3 and "| pendulum (twin) | td3 (learning_rate=0.0003) | 2 |" in table
    )


def test_curves_are_one_png_per_task(sweep: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    written = plot_curves(report([sweep]), tmp_path / "curves")
    assert [p.name for p in written] == ["curves-pendulum--twin.png"]
    assert written[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_cli_prints_and_writes_the_table(sweep: Path, tmp_path: Path) -> None:
    done = CliRunner().invoke(main, ["report", str(sweep), "-o", str(tmp_path / "table.md")])
    assert done.exit_code == 0, done.output
    assert "| task | algorithm | seeds | final eval |" in done.output
    assert (tmp_path / "table.md").read_text().startswith("| task | algorithm |")


def test_a_folder_without_runs_is_a_clear_error(tmp_path: Path) -> None:
    done = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert done.exit_code != 0 and "no robotkit run directories in" in done.output
    assert "Traceback" not in done.output


def test_a_gymnasium_task_row_names_no_device_and_no_safety_trips(tmp_path: Path) -> None:
    """A gym: task has neither a twin nor a safety loop: its row shows neither."""
    config = dataclasses.replace(TINY, robot="gym:Pendulum-v1", steps=400, eval_interval=200)
    loop.train(config, tmp_path / "gym-run")
    loop.train(TINY, tmp_path / "robot-run")
    table = markdown_table(report([tmp_path]))
    gym_row = next(line for line in table.splitlines() if "gym:Pendulum-v1" in line)
    robot_row = next(line for line in table.splitlines() if "pendulum (twin)" in line)
    assert gym_row.startswith("| gym:Pendulum-v1 | td3 |") and gym_row.endswith("| — |")
    assert not robot_row.endswith("| — |")  # the twin's safety loop counts its trips


class StopAt(Callback):
    """Stops the run at ``step``, as Ctrl-C would (a checkpoint is saved there)."""

    def __init__(self, step: int) -> None:
        self.step = step

    def on_step(self, trainer: Any) -> bool | None:
        return trainer.step < self.step


def test_a_run_stopped_short_of_its_steps_is_not_reported_as_finished(
    sweep: Path, tmp_path: Path
) -> None:
    root = tmp_path / "runs"
    shutil.copytree(sweep / "td3-seed0", root / "td3-seed0")
    loop.train(dataclasses.replace(TINY, seed=1), root / "td3-seed1", callbacks=[StopAt(451)])
    assert RunDir.open(root / "td3-seed1").completed_steps() == 451
    rows = report([root])
    assert [(row.label, row.seeds) for row in rows] == [("td3", 1)]
    done = CliRunner().invoke(main, ["report", str(root)])
    assert done.exit_code == 0, done.output
    assert "| pendulum (twin) | td3 | 1 |" in done.output
    assert "warning: left out 1 run(s) short of their steps: td3-seed1 (451 of 600 steps)" in (
        done.output
    )
    shutil.rmtree(root / "td3-seed0")
    done = CliRunner().invoke(main, ["report", str(root)])
    assert done.exit_code == 1
    assert "no finished runs to report: td3-seed1 (451 of 600 steps) stopped short" in done.output


def test_report_on_devices_scores_each_runs_best_policy_per_device(
    sweep: Path, tmp_path: Path
) -> None:
    """On the twin each run's best policy scores what its best evaluation did (the same
    seeded episode), so the twin column is the seeds' best: mean ± std over seeds."""
    done = CliRunner().invoke(
        main,
        ["report", str(sweep), "--device", "twin", "--device", "twin://hardware",
         "--episodes", "1", "-o", str(tmp_path / "table.md")],
    )  # fmt: skip
    assert done.exit_code == 0, done.output
    best = [RunDir.open(sweep / f"td3-seed{seed}").best_eval() for seed in (0, 1)]
    means = [value[1] for value in best if value is not None]
    mean, spread = sum(means) / 2, abs(means[0] - means[1]) / 2
    lines = (tmp_path / "table.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if "on `twin`" in line)
    assert lines[start].endswith("| on `twin` | on `twin://hardware` |")
    row = next(line for line in lines[start:] if "learning_rate=0.0003) | 2 |" in line)
    assert row.split(" | ")[3].startswith(f"{mean:,.1f} ± {spread:,.1f} (")
    assert "/2 upright)" in row.split(" | ")[4]


@pytest.mark.slow  # about 15 s
def test_a_device_a_run_cannot_be_scored_on_leaves_its_cells_empty_and_says_why(
    sweep: Path, tmp_path: Path
) -> None:
    done = CliRunner().invoke(
        main,
        ["report", str(sweep), "--device", "twin://nosuch", "--device", "twin",
         "--episodes", "1", "-o", str(tmp_path / "table.md")],
    )  # fmt: skip
    assert done.exit_code == 0 and "Traceback" not in done.output
    assert done.output.count("on twin://nosuch left out: ") == 3  # each run says why
    matrix = (tmp_path / "table.md").read_text().split("on `twin://nosuch`")[1]
    assert "| 2 | — | -" in matrix  # no score on the unknown twin, scores on the real one
