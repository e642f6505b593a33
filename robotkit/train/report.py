"""``robotkit report``: a table in the paper's form, and learning curves, from any set of run
directories (a sweep's, a bench's, or runs of your own).

Runs are grouped by task (robot and device) and by algorithm (with the GRU's width where the
algorithm has one); each group's seeds give one row:

- the final evaluation, mean ± std over seeds;
- the best evaluation, mean ± std over seeds, and the mean of the top 5 seeds' best (the
  paper's Table I reports the top 5 of 10 seeds), over as many seeds as there are when fewer;
- the steps until an evaluation first reached the solved return, averaged over the seeds that
  got there, with how many did;
- mean |Δaction| over each run's last 40 training episodes, and the safety trips per run.

Only finished runs count: a run whose last checkpoint is short of its planned ``--steps``
(stopped by Ctrl-C, a kill or a silent device) is left out of the rows, and
:func:`stopped_short` names it, unless its last evaluation reached the solved return (what
``--stop-when-solved`` stops at).

Curves: the evaluation mean against env steps, the mean over seeds with a band of ± one
standard deviation (the paper's Fig. 2), one PNG per task.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robotkit.agents.registry import get_algo
from robotkit.robots import get_robot
from robotkit.robots.gym_task import is_gym_task
from robotkit.train.rundir import RunDir

TOP_SEEDS = 5
"""The paper reports the mean of the top 5 seeds."""
LAST_EPISODES = 40
"""|Δaction| is averaged over each run's last this many training episodes."""


@dataclass(frozen=True)
class RunCurve:
    """One run's evaluations and training figures, read from its ``metrics.csv``."""

    path: Path
    task: str
    label: str
    seed: int
    settings: tuple[tuple[str, str], ...]
    """The config's fields that shape learning (not the seed, budget or speed settings)."""
    eval_steps: tuple[int, ...]
    eval_means: tuple[float, ...]
    delta_action: float
    safety_trips: float
    solved_return: float | None
    steps_done: int = 0
    """Env steps of the run's last checkpoint."""
    steps_planned: int = 0
    """The run's ``--steps``."""

    @property
    def finished(self) -> bool:
        """Trained to its planned steps, or stopped where it reached the solved return."""
        if self.steps_done >= self.steps_planned:
            return True
        level = self.solved_return
        return level is not None and bool(self.eval_means) and self.eval_means[-1] >= level

    def describe_progress(self) -> str:
        return f"{self.path.name} ({self.steps_done:,} of {self.steps_planned:,} steps)"

    @property
    def final(self) -> float:
        return self.eval_means[-1] if self.eval_means else math.nan

    @property
    def best(self) -> float:
        return max(self.eval_means) if self.eval_means else math.nan

    def steps_to(self, level: float) -> int | None:
        """The env steps of the first evaluation at or above ``level``, if one was."""
        pairs = zip(self.eval_steps, self.eval_means, strict=True)
        return next((step for step, mean in pairs if mean >= level), None)


@dataclass(frozen=True)
class ReportRow:
    """One algorithm on one task, over its seeds."""

    task: str
    label: str
    runs: list[RunCurve] = field(default_factory=list)

    @property
    def seeds(self) -> int:
        return len(self.runs)

    def _values(self, name: str) -> np.ndarray:
        values = np.array([getattr(run, name) for run in self.runs], dtype=float)
        return values[~np.isnan(values)]

    def mean_std(self, name: str) -> tuple[float, float]:
        values = self._values(name)
        if not len(values):
            return math.nan, math.nan
        return float(values.mean()), float(values.std())

    def top_best(self, count: int = TOP_SEEDS) -> float:
        """The mean of the ``count`` highest best evaluations (all, when fewer seeds)."""
        values = np.sort(self._values("best"))[::-1][:count]
        return float(values.mean()) if len(values) else math.nan

    def solved(self) -> tuple[int, float]:
        """How many seeds reached the solved return, and their mean steps until then."""
        level = self.runs[0].solved_return if self.runs else None
        if level is None:
            return 0, math.nan
        steps = [s for run in self.runs if (s := run.steps_to(level)) is not None]
        return len(steps), float(np.mean(steps)) if steps else math.nan


def find_runs(paths: Iterable[Path]) -> list[Path]:
    """Every run directory at or below ``paths`` (a folder holding a ``config.json``),
    sorted; ValueError if there is none."""
    found: set[Path] = set()
    for path in paths:
        if (path / "config.json").is_file():
            found.add(path)
        elif path.is_dir():
            found.update(config.parent for config in path.rglob("config.json"))
        else:
            raise ValueError(f"{path} is neither a run directory nor a folder of runs")
    runs = sorted(p for p in found if (p / "metrics.csv").is_file())
    if not runs:
        raise ValueError(f"no robotkit run directories in {', '.join(map(str, paths))}")
    return runs


NOT_SHAPING = frozenset(
    {"seed", "encoder_seed", "steps", "device", "buffer_size", "checkpoint_interval",
     "compile_update", "torch_threads", "tune_allocator", "flush_denormals", "learner",
     "matmul_precision", "fast_path", "format_version", "control_priority"}
)  # fmt: skip
"""Config fields two runs may differ in and still be seeds of one experiment."""


def read_curve(path: Path) -> RunCurve:
    run = RunDir.open(path)
    config = run.config
    fields = json.loads(config.to_json())
    settings = tuple(sorted((k, json.dumps(v)) for k, v in fields.items() if k not in NOT_SHAPING))
    rows = run.read_metrics()
    evals = [(int(r["steps"]), r["eval_mean"]) for r in rows if not math.isnan(r["eval_mean"])]
    episodes = [r for r in rows if not math.isnan(r["episode_return"])]
    last = episodes[-LAST_EPISODES:]
    gym_task = is_gym_task(config.robot)
    has_gru = get_algo(config.algo).encoder.startswith("gru")
    label = f"{config.algo} h{config.encoder_hidden}" if has_gru else config.algo
    return RunCurve(
        path=path,
        task=config.robot if gym_task else f"{config.robot} ({config.device})",
        label=label,
        seed=config.seed,
        settings=settings,
        eval_steps=tuple(step for step, _ in evals),
        eval_means=tuple(mean for _, mean in evals),
        delta_action=float(np.mean([r["mean_abs_delta_action"] for r in last]))
        if last
        else math.nan,
        safety_trips=float(sum(r["safety_trips"] for r in episodes))
        if episodes and not gym_task
        else math.nan,  # a Gymnasium task has no safety loop: the column shows —
        solved_return=get_robot(config.robot).solved_return,
        steps_done=run.completed_steps(),
        steps_planned=config.steps,
    )


def group(curves: Sequence[RunCurve]) -> list[ReportRow]:
    """One row per task, algorithm and settings. Where one algorithm ran with several
    settings on a task, each row's label names the settings it differs in."""
    runs: dict[tuple[str, str, tuple[tuple[str, str], ...]], list[RunCurve]] = {}
    for curve in curves:
        runs.setdefault((curve.task, curve.label, curve.settings), []).append(curve)
    rows = []
    for task, label, settings in sorted(runs):
        siblings = [key[2] for key in runs if key[:2] == (task, label)]
        differing = sorted({item for other in siblings for item in set(settings) ^ set(other)})
        names = {name for name, _ in differing}
        shown = ", ".join(f"{name}={value}" for name, value in settings if name in names)
        full_label = f"{label} ({shown})" if shown else label
        rows.append(ReportRow(task, full_label, runs[(task, label, settings)]))
    return rows


def _number(value: float, digits: int = 1) -> str:
    return "—" if math.isnan(value) else f"{value:,.{digits}f}"


def markdown_table(rows: Sequence[ReportRow]) -> str:
    """The report's table, one line per algorithm and task."""
    lines = [
        "| task | algorithm | seeds | final eval | best eval | top-5 best | solved | "
        "steps until solved | mean abs(Δaction) | safety trips |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        final, final_std = row.mean_std("final")
        best, best_std = row.mean_std("best")
        solved_count, solved_steps = row.solved()
        delta, _ = row.mean_std("delta_action")
        trips, _ = row.mean_std("safety_trips")
        lines.append(
            f"| {row.task} | {row.label} | {row.seeds} | {_number(final)} ± {_number(final_std)} "
            f"| {_number(best)} ± {_number(best_std)} | {_number(row.top_best())} | "
            f"{solved_count}/{row.seeds} | {_number(solved_steps, 0)} | {_number(delta, 3)} | "
            f"{_number(trips, 0)} |"
        )
    return "\n".join(lines)


def plot_curves(rows: Sequence[ReportRow], folder: Path) -> list[Path]:
    """One PNG per task: each algorithm's mean evaluation over seeds with a ± std band,
    on the evaluation steps all its seeds share."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for task in sorted({row.task for row in rows}):
        task_rows = [row for row in rows if row.task == task]
        figure, axes = plt.subplots(figsize=(7, 4.5))
        for row in task_rows:
            length = min(len(run.eval_means) for run in row.runs)
            if length == 0:
                continue
            steps = np.array(row.runs[0].eval_steps[:length])
            values = np.array([run.eval_means[:length] for run in row.runs])
            mean, std = values.mean(axis=0), values.std(axis=0)
            axes.plot(steps, mean, label=f"{row.label} ({row.seeds} seeds)")
            axes.fill_between(steps, mean - std, mean + std, alpha=0.2)
        solved = task_rows[0].runs[0].solved_return
        if solved is not None:
            axes.axhline(solved, color="grey", linestyle=":", label=f"solved ({solved:g})")
        axes.set_xlabel("env steps")
        axes.set_ylabel("evaluation return (mean over seeds ± std)")
        axes.set_title(task)
        axes.legend(loc="lower right")
        figure.tight_layout()
        name = "".join(c if c.isalnum() else "-" for c in task).strip("-")
        path = folder / f"curves-{name}.png"
        figure.savefig(path, dpi=120)
        plt.close(figure)
        written.append(path)
    return written


def read_curves(paths: Iterable[Path]) -> list[RunCurve]:
    """The curve of every run directory at or below ``paths``, finished or not."""
    return [read_curve(path) for path in find_runs(paths)]


def report(paths: Iterable[Path]) -> list[ReportRow]:
    """The rows of the finished runs at or below ``paths``; ValueError naming the runs
    that stopped short if none finished."""
    return rows_of(read_curves(paths))


def rows_of(curves: Sequence[RunCurve]) -> list[ReportRow]:
    """:func:`group` of the finished ``curves``; ValueError if none finished."""
    finished = [curve for curve in curves if curve.finished]
    if not finished:
        short = ", ".join(curve.describe_progress() for curve in stopped_short(curves))
        raise ValueError(
            f"no finished runs to report: {short} stopped short of their planned steps "
            "(--resume continues each)"
        )
    return group(finished)


def stopped_short(curves: Sequence[RunCurve]) -> list[RunCurve]:
    """The ``curves`` of runs short of their planned steps (left out of the rows)."""
    return [curve for curve in curves if not curve.finished]
