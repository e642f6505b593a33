"""Learning on the pendulum twin: R-TD3, RA-TD3, TD3, stack-TD3, SAC (and DQN, R-DQN on the
discrete twin), several seeds, printed like the paper's Table I.

    python bench/learning.py                                   # 7 algorithms x 3 seeds
    python bench/learning.py --steps 20000 --seeds 0 --algos td3 r-td3   # a quick look
    python bench/learning.py --algos dqn r-dqn                 # the discrete pendulum
    python bench/learning.py --algos r-td3 --encoder-hidden 128 64 32   # GRU widths
    python bench/learning.py --out runs/bench && robotkit plot runs/bench/* -o curves.png
    python bench/learning.py --summary-only --out runs/bench --summaries bench/learning-results/x
    python bench/learning.py --algos td3 r-td3 --steps 200000 --jobs 2 --reference \
        --out /work/runs/table -- --observation-norm typical   # trainer options after --

Each run is a ``robotkit train`` process with its own run directory under ``--out``; ``--jobs``
of them run at once. Run again with the same ``--out`` and finished runs are kept, and
interrupted ones resume from their last checkpoint.

For each algorithm: the final evaluation's mean return (10 episodes without exploration)
averaged over seeds ± one standard deviation across seeds, the best evaluation, the env
steps until an evaluation first reaches the solved return (-200), averaged over the seeds
that got there, the mean |Δaction| of the last 40 training episodes and the safety trips
over the run. ``--summaries DIR`` writes each run's summary (``bench/summary.py``: final,
best and the evaluation curve, with the device and trainer options) as
``DIR/ROW-seedN.json``, the small record bench/ commits of a run. ``--reference`` adds the
model-based swing-up controller's row (10 episodes per seed, seeded as the evaluations
are), ``--reference-mpc`` the sampling planner's
(``robotkit rollout pendulum --policy mpc``), the upper reference. A benchmark prints
figures; it asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import numpy as np
from summary import summary_record, write_summary

import robotkit  # noqa: F401 - registers the envs
from robotkit.agents.registry import get_algo
from robotkit.robots import get_robot
from robotkit.train.config import TrainConfig
from robotkit.train.loop import EVAL_SEED_OFFSET
from robotkit.train.report import read_curve
from robotkit.train.rundir import RunDir

DEFAULT_ALGOS = ("r-td3", "ra-td3", "td3", "stack-td3", "sac", "dqn", "r-dqn")


class Summary(NamedTuple):
    """One table row, over the seeds' runs."""

    final_mean: float
    final_std: float
    best: float
    solved_runs: int
    runs: int
    steps_to_solve: float
    """Mean over the runs that solved it; NaN where none did."""
    delta_action: float = math.nan
    """Mean |Δaction| over each run's last 40 training episodes, averaged over runs."""
    safety_trips: float = math.nan
    """Safety trips over each run, averaged over runs."""
    steps_to_threshold: float = math.nan
    """Mean over the runs that got there of the steps until an evaluation first reached
    ``--threshold`` (-500: the swing-up found); NaN where none did."""


def summarise(run_dirs: list[Path], solved: float, threshold: float = -500.0) -> Summary:
    """One row over ``run_dirs``, from the curves ``robotkit report`` reads (a run without
    an evaluation yet counts in ``runs`` only)."""
    curves = [curve for curve in map(read_curve, run_dirs) if curve.eval_means]
    finals = [curve.final for curve in curves]
    bests = [curve.best for curve in curves]
    solved_at = [s for curve in curves if (s := curve.steps_to(solved)) is not None]
    reached = [s for curve in curves if (s := curve.steps_to(threshold)) is not None]
    deltas = [c.delta_action for c in curves if not math.isnan(c.delta_action)]
    trips = [c.safety_trips for c in curves if not math.isnan(c.safety_trips)]
    return Summary(
        final_mean=float(np.mean(finals)) if finals else math.nan,
        final_std=float(np.std(finals)) if finals else 0.0,
        best=float(np.mean(bests)) if bests else math.nan,
        solved_runs=len(solved_at),
        runs=len(run_dirs),
        steps_to_solve=float(np.mean(solved_at)) if solved_at else math.nan,
        delta_action=float(np.mean(deltas)) if deltas else math.nan,
        safety_trips=float(np.mean(trips)) if trips else math.nan,
        steps_to_threshold=float(np.mean(reached)) if reached else math.nan,
    )


def reference_row(
    seeds: list[int], device: str, solved: float, policy: str = "swing-up"
) -> Summary:
    """A model-based controller (``swing-up``, or ``mpc``: the sampling planner): 10 episodes
    per seed, the first reset seeded as the evaluations' (seed + 100), as one 'final
    evaluation' per seed."""
    from robotkit.rollout import RolloutPolicy, run_rollout

    means = []
    for seed in seeds:
        results = run_rollout(
            "pendulum", RolloutPolicy.parse(policy), 10, seed + EVAL_SEED_OFFSET, device=device
        )
        means.append(float(np.mean([r.episode_return for r in results])))
    solved_runs = sum(mean >= solved for mean in means)
    return Summary(
        final_mean=float(np.mean(means)),
        final_std=float(np.std(means)),
        best=float(np.max(means)),
        solved_runs=solved_runs,
        runs=len(seeds),
        steps_to_solve=0.0 if solved_runs else math.nan,
    )


def rows_to_run(algos: list[str], widths: list[int]) -> list[tuple[str, int | None]]:
    """(algorithm, GRU width) per table row: one row per width for the algorithms with a GRU
    encoder (R-, RA-), one row (width None) for the others."""
    rows: list[tuple[str, int | None]] = []
    for algo in algos:
        if get_algo(algo).encoder.startswith("gru"):
            rows += [(algo, width) for width in widths]
        else:
            rows.append((algo, None))
    return rows


class Run(NamedTuple):
    """One training run of the table."""

    name: str
    algo: str
    width: int | None
    seed: int
    run_dir: Path


def finished(run: Run, steps: int) -> bool:
    """Whether ``run`` already trained ``steps`` steps (its last metrics row says so)."""
    if not (run.run_dir / "config.json").is_file():
        return False
    rows = RunDir.open(run.run_dir).read_metrics()
    return bool(rows) and rows[-1]["steps"] >= steps


def train_command(run: Run, args: argparse.Namespace, trainer_options: list[str]) -> list[str]:
    """The ``robotkit train`` command of ``run``: a new run, or ``--resume`` of one that
    has a checkpoint (one without is started afresh)."""
    command = [sys.executable, "-m", "robotkit", "train", "pendulum", "--algo", run.algo]
    command += ["--run-dir", str(run.run_dir), "--steps", str(args.steps), "--quiet"]
    has_checkpoint = (run.run_dir / "checkpoints" / "latest").exists()
    if has_checkpoint:
        return [*command, "--resume"]
    shutil.rmtree(run.run_dir, ignore_errors=True)
    command += ["--seed", str(run.seed), "--device", args.device]
    command += ["--eval-interval", str(args.eval_interval)]
    command += ["--eval-episodes", str(args.eval_episodes), "--threads", str(args.threads)]
    command += ["--checkpoint-interval", str(max(min(args.steps // 4, 10_000), 1))]
    command += ["--buffer-size", str(min(args.steps + 1_000, 1_000_000))]
    if args.warmup_steps is not None:
        command += ["--warmup-steps", str(args.warmup_steps)]
    if run.width is not None:
        command += ["--encoder-hidden", str(run.width)]
    return command + trainer_options


def train_one(run: Run, args: argparse.Namespace, trainer_options: list[str]) -> str:
    """Train (or resume, or skip) one run; a line saying how it went."""
    if finished(run, args.steps):
        return f"  {run.name} seed {run.seed}: already trained"
    start = time.perf_counter()
    done = subprocess.run(
        train_command(run, args, trainer_options), capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"{run.name} seed {run.seed} failed: {done.stderr.strip()}")
    return (
        f"  {run.name} seed {run.seed}: {done.stdout.strip()} ({time.perf_counter() - start:.0f} s)"
    )


def write_run_summary(
    run: Run, folder: Path, args: argparse.Namespace, trainer_options: list[str]
) -> None:
    """``run``'s summary as ``folder/ROW-seedN.json`` (nothing for a run without an
    evaluation yet)."""
    rows = RunDir.open(run.run_dir).read_metrics()
    evaluations = [
        (int(row["steps"]), row["eval_mean"], row["eval_std"])
        for row in rows
        if not math.isnan(row["eval_mean"])
    ]
    if not evaluations:
        return
    record = summary_record(
        run.name,
        run.seed,
        evaluations,
        args.threshold,
        device=args.device,
        steps=int(rows[-1]["steps"]),
        trainer_options=trainer_options,
    )
    write_summary(folder / f"{run.name.replace(' ', '-')}-seed{run.seed}.json", record)


def print_table(results: dict[str, Summary], threshold: float) -> None:
    print()
    print(
        f"{'algorithm':14s} | {'final eval (mean ± std over seeds)':>34s} | {'best':>8s} |"
        f" solved | steps until solved | steps to {threshold:g} | mean abs(Δaction) |"
        " safety trips"
    )
    print("-" * 150)
    for name, row in results.items():
        steps = row.steps_to_solve
        solved_text = "—" if math.isnan(steps) else f"{steps:,.0f}"
        delta = "—" if math.isnan(row.delta_action) else f"{row.delta_action:.3f}"
        trips = "—" if math.isnan(row.safety_trips) else f"{row.safety_trips:,.0f}"
        reached = row.steps_to_threshold
        reached_text = "—" if math.isnan(reached) else f"{reached:,.0f}"
        print(
            f"{name:14s} | {row.final_mean:22.1f} ± {row.final_std:9.1f} | {row.best:8.1f} | "
            f"{row.solved_runs}/{row.runs}    | {solved_text:>18s} | {reached_text:>13s} | "
            f"{delta:>17s} | {trips:>12s}"
        )


def main() -> None:
    arguments = sys.argv[1:]
    trainer_options: list[str] = []
    if "--" in arguments:
        split = arguments.index("--")
        arguments, trainer_options = arguments[:split], arguments[split + 1 :]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=list(DEFAULT_ALGOS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=100_000, help="env steps per run")
    parser.add_argument("--warmup-steps", type=int, default=None, help="[algorithm default]")
    parser.add_argument("--eval-interval", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="twin", help="twin, twin://hardware, ... [twin]")
    parser.add_argument("--jobs", type=int, default=1, help="runs at once [1]")
    parser.add_argument("--reference", action="store_true", help="add the swing-up row")
    parser.add_argument(
        "--reference-mpc",
        action="store_true",
        help="add the sampling planner's row (70-100 s per seed on 2 busy cores)",
    )
    parser.add_argument(
        "--threshold", type=float, default=-500.0, help="a column of steps to this eval [-500]"
    )
    parser.add_argument(
        "--summary-only", action="store_true", help="train nothing: the table of --out's runs"
    )
    parser.add_argument("--out", type=Path, default=None, help="keep the runs here")
    parser.add_argument(
        "--summaries", type=Path, default=None, help="write each run's summary JSON here"
    )
    parser.add_argument(
        "--encoder-hidden",
        nargs="+",
        type=int,
        default=[TrainConfig().encoder_hidden],
        help="GRU widths to train R-/RA- algorithms with, each a row of its own",
    )
    args = parser.parse_args(arguments)
    if min(args.encoder_hidden) < 1:
        parser.error("--encoder-hidden widths must be at least 1")
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")

    out = args.out or Path(tempfile.mkdtemp(prefix="robotkit-learning-"))
    out.mkdir(parents=True, exist_ok=True)
    solved = get_robot("pendulum").solved_return
    assert solved is not None
    extra = f"; trainer options {' '.join(trainer_options)}" if trainer_options else ""
    print(
        f"pendulum {args.device}, {args.steps:,} steps, seeds {args.seeds}, eval every "
        f"{args.eval_interval:,} steps x {args.eval_episodes} episodes{extra}; runs in {out}",
        flush=True,
    )
    rows: dict[str, list[Run]] = {}
    for algo, width in rows_to_run(args.algos, args.encoder_hidden):
        name = algo if width is None else f"{algo} h{width}"
        rows[name] = [
            Run(name, algo, width, seed, out / f"pendulum-{name.replace(' ', '-')}-seed{seed}")
            for seed in args.seeds
        ]
    runs = [run for row in rows.values() for run in row]
    if not args.summary_only:
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            for line in pool.map(lambda run: train_one(run, args, trainer_options), runs):
                print(line, flush=True)

    results = {
        name: summarise([r.run_dir for r in row if r.run_dir.is_dir()], solved, args.threshold)
        for name, row in rows.items()
    }
    if args.summaries is not None:
        for run in runs:
            if run.run_dir.is_dir():
                write_run_summary(run, args.summaries, args, trainer_options)
    if args.reference:
        results["swing-up (ref)"] = reference_row(args.seeds, args.device, solved)
    if args.reference_mpc:
        results["mpc (ref)"] = reference_row(args.seeds, args.device, solved, "mpc")
    print_table(results, args.threshold)


if __name__ == "__main__":
    main()
