"""Learning on the pendulum twin: R-TD3, RA-TD3, TD3, stack-TD3, SAC (and DQN, R-DQN on the
discrete twin), several seeds, printed like the paper's Table I.

    python bench/learning.py                                   # 7 algorithms x 3 seeds
    python bench/learning.py --steps 20000 --seeds 0 --algos td3 r-td3   # a quick look
    python bench/learning.py --algos dqn r-dqn                 # the discrete pendulum
    python bench/learning.py --algos r-td3 --encoder-hidden 128 64 32   # GRU widths
    python bench/learning.py --out runs/bench && robotkit plot runs/bench/* -o curves.png

For each algorithm: the final evaluation's mean return (10 episodes without exploration)
averaged over seeds ± one standard deviation across seeds, the best evaluation, and the
env steps until an evaluation first reaches the solved return (-200), averaged over the
seeds that got there. A benchmark prints figures; it asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

import robotkit  # noqa: F401 - registers the envs
from robotkit.agents.registry import get_algo
from robotkit.robots import get_robot
from robotkit.train.config import TrainConfig
from robotkit.train.loop import train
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


def summarise(run_dirs: list[Path], solved: float) -> Summary:
    finals, bests, solved_at = [], [], []
    for run_dir in run_dirs:
        rows = RunDir.open(run_dir).read_metrics()
        evals = [(r["steps"], r["eval_mean"]) for r in rows if not math.isnan(r["eval_mean"])]
        if not evals:
            continue
        finals.append(evals[-1][1])
        bests.append(max(v for _, v in evals))
        first = next((s for s, v in evals if v >= solved), None)
        if first is not None:
            solved_at.append(first)
    return Summary(
        final_mean=float(np.mean(finals)) if finals else math.nan,
        final_std=float(np.std(finals)) if finals else 0.0,
        best=float(np.mean(bests)) if bests else math.nan,
        solved_runs=len(solved_at),
        runs=len(run_dirs),
        steps_to_solve=float(np.mean(solved_at)) if solved_at else math.nan,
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=list(DEFAULT_ALGOS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=100_000, help="env steps per run")
    parser.add_argument("--warmup-steps", type=int, default=None, help="[algorithm default]")
    parser.add_argument("--eval-interval", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="keep the runs here")
    parser.add_argument(
        "--encoder-hidden",
        nargs="+",
        type=int,
        default=[TrainConfig().encoder_hidden],
        help="GRU widths to train R-/RA- algorithms with, each a row of its own",
    )
    args = parser.parse_args()
    if min(args.encoder_hidden) < 1:
        parser.error("--encoder-hidden widths must be at least 1")

    out = args.out or Path(tempfile.mkdtemp(prefix="robotkit-learning-"))
    solved = get_robot("pendulum").solved_return
    assert solved is not None
    print(
        f"pendulum twin, {args.steps:,} steps, seeds {args.seeds}, eval every "
        f"{args.eval_interval:,} steps x {args.eval_episodes} episodes; runs in {out}"
    )
    results = {}
    for algo, width in rows_to_run(args.algos, args.encoder_hidden):
        name = algo if width is None else f"{algo} h{width}"
        run_dirs = []
        for seed in args.seeds:
            run_dir = out / f"pendulum-{name.replace(' ', '-')}-seed{seed}"
            config = TrainConfig(
                algo=algo,
                encoder_hidden=width or TrainConfig().encoder_hidden,
                steps=args.steps,
                seed=seed,
                warmup_steps=args.warmup_steps,
                eval_interval=args.eval_interval,
                eval_episodes=args.eval_episodes,
                checkpoint_interval=max(args.steps // 4, 1),
                buffer_size=min(args.steps + 1_000, 1_000_000),
                torch_threads=args.threads,
            )
            start = time.perf_counter()
            result = train(config, run_dir)
            print(
                f"  {name} seed {seed}: final eval {result.last_eval_mean:9.1f} "
                f"({time.perf_counter() - start:.0f} s)",
                flush=True,
            )
            run_dirs.append(run_dir)
        results[name] = summarise(run_dirs, solved)

    print()
    print(
        f"{'algorithm':14s} | {'final eval (mean ± std over seeds)':>34s} | {'best':>8s} |"
        f" solved | steps until solved"
    )
    print("-" * 94)
    for name, row in results.items():
        steps = row.steps_to_solve
        solved_text = "—" if math.isnan(steps) else f"{steps:,.0f}"
        print(
            f"{name:14s} | {row.final_mean:22.1f} ± {row.final_std:9.1f} | {row.best:8.1f} | "
            f"{row.solved_runs}/{row.runs}    | {solved_text}"
        )


if __name__ == "__main__":
    main()
