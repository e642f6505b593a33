"""Learning bench, quadruped: R-TD3 against TD3 on the twin, as the paper's section V-D.

Trains each algorithm for each seed (default: R-TD3 and TD3, seeds 0-2, 200,000 steps =
the paper's 400 episodes of 500 steps) with the trainer's library API, then runs the final
policy and the run's best-evaluated one (``checkpoints/best``) without exploration and
prints, per run and per algorithm, the distance walked
along the commanded heading per episode, the mean |Δaction| between successive steps (how
hard the policy works the servos: the paper's TD3 stripped their gears), the return and
how many test episodes ended in a fall. Target (issue 7): R-TD3 walks forward at least
1 m per episode and beats TD3.

    python bench/learning_quadruped.py                         # the full bench (hours)
    python bench/learning_quadruped.py --steps 2000 --seeds 0  # a smoke run (minutes)
    python bench/learning_quadruped.py --jobs 6                # one process per run
    python bench/learning_quadruped.py --reuse                 # re-test runs in --out
    python bench/learning_quadruped.py --matmul-precision bfloat16 --algos r-td3

Measured (the full bench, ``--jobs 3`` on a shared 2-core machine, December 2026; R-TD3
59 min and TD3 35 min per run; 10 test episodes per policy; details in
``bench/README_train.md``): R-TD3 walked 6.83 ± 1.14 m per episode over 3 seeds (6.38, 5.72,
8.40; 5 falls in 30 test episodes), TD3 2.41 ± 2.58 m (0.90, 6.05, 0.29; 15 falls). Each
run's best-evaluated policy: R-TD3 the same (its best evaluations were its last), TD3
5.18 ± 2.66 m (7.56, 6.52, 1.47; 6 falls). Target met on both. At half the budget (100k
steps) neither walked reliably: R-TD3 learns its gait between 135k and 200k steps.

Needs the ``train`` extra (torch). Run directories go under ``--out``; a summary JSON
is written there too.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import robotkit  # noqa: F401  (registers the envs)

TEST_SEED_OFFSET = 1000
"""Test episodes use a twin seeded apart from training (seed) and evaluation (seed + 100)."""


@dataclass(frozen=True)
class RunResult:
    algo: str
    seed: int
    steps: int
    train_minutes: float
    distance_m: float
    """Mean distance walked along the heading per test episode."""
    distance_std_m: float
    mean_abs_delta_action: float
    """Mean over test steps of mean_i |a_t,i − a_t−1,i| (action units, range 0-2)."""
    test_return: float
    falls: int
    test_episodes: int
    last_eval_mean: float
    run_dir: str
    best_step: int
    """Step of the best evaluation, whose policy the run kept (``checkpoints/best``)."""
    best_distance_m: float
    best_distance_std_m: float
    best_mean_abs_delta_action: float
    best_falls: int


def test_policy(
    run_dir: Path, seed: int, episodes: int, checkpoint: str = "latest"
) -> dict[str, Any]:
    """Run the run's ``checkpoint`` policy (latest or best) without exploration on a fresh
    twin."""
    import torch

    from robotkit.train.rundir import RunDir

    policy = RunDir.open(run_dir).load_policy(checkpoint)
    env = gym.make("robotkit/Quadruped-v0")
    distances, returns, deltas, falls = [], [], [], 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + TEST_SEED_OFFSET if episode == 0 else None)
        state = policy.initial_state(1)
        previous: np.ndarray | None = None
        total, done, info = 0.0, False, dict[str, Any]()
        while not done:
            with torch.inference_mode():
                out, *state_list = policy(torch.from_numpy(obs).unsqueeze(0), *state)
            state = tuple(state_list)
            action = out[0].numpy()
            if previous is not None:
                deltas.append(float(np.mean(np.abs(action - previous))))
            previous = action
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            done = terminated or truncated
        falls += int(terminated)
        distances.append(float(info["episode_distance_m"]))
        returns.append(total)
    env.close()
    return {
        "distance_m": float(np.mean(distances)),
        "distance_std_m": float(np.std(distances)),
        "mean_abs_delta_action": float(np.mean(deltas)) if deltas else 0.0,
        "test_return": float(np.mean(returns)),
        "falls": falls,
        "test_episodes": episodes,
    }


def run_one(algo: str, seed: int, args: argparse.Namespace) -> RunResult:
    from robotkit.train import TrainConfig, train
    from robotkit.train.rundir import RunDir

    warmup = args.warmup_steps
    if warmup is None and args.steps < 100_000:
        warmup = args.steps // 4  # the default 25k would leave a short run nothing to learn
    config = TrainConfig(
        robot="quadruped",
        algo=algo,
        steps=args.steps,
        seed=seed,
        warmup_steps=warmup,
        eval_interval=min(5_000, args.steps),
        eval_episodes=args.eval_episodes,
        checkpoint_interval=min(10_000, args.steps),
        matmul_precision=args.matmul_precision,
    )
    precision = "" if args.matmul_precision == "float32" else f"-{args.matmul_precision}"
    run_dir = Path(args.out) / f"quadruped-{algo}{precision}-seed{seed}"
    if args.reuse and (run_dir / "config.json").is_file():
        steps, minutes, last_eval = _finished(run_dir)
    else:
        started = time.perf_counter()
        result = train(config, run_dir)
        steps, last_eval = result.steps, result.last_eval_mean
        minutes = (time.perf_counter() - started) / 60
    tested = test_policy(run_dir, seed, args.test_episodes)
    best = test_policy(run_dir, seed, args.test_episodes, checkpoint="best")
    best_record = RunDir.open(run_dir).best_eval()
    return RunResult(
        algo=algo,
        seed=seed,
        steps=steps,
        train_minutes=minutes,
        last_eval_mean=last_eval,
        run_dir=str(run_dir),
        best_step=best_record[0] if best_record else 0,
        best_distance_m=best["distance_m"],
        best_distance_std_m=best["distance_std_m"],
        best_mean_abs_delta_action=best["mean_abs_delta_action"],
        best_falls=best["falls"],
        **tested,
    )


def _finished(run_dir: Path) -> tuple[int, float, float]:
    """(steps, minutes, last eval mean) of a run trained earlier, from its metrics."""
    from robotkit.train.rundir import RunDir

    rows = RunDir.open(run_dir).read_metrics()
    evals = [row["eval_mean"] for row in rows if not math.isnan(row["eval_mean"])]
    last = rows[-1] if rows else {"steps": 0.0, "time_s": math.nan}
    return int(last["steps"]), last["time_s"] / 60, evals[-1] if evals else math.nan


def _row(r: RunResult) -> str:
    return (
        f"{r.algo:7s} seed {r.seed}  {r.steps:7d} steps {r.train_minutes:6.1f} min  "
        f"distance {r.distance_m:+6.2f} ± {r.distance_std_m:4.2f} m  "
        f"|Δa| {r.mean_abs_delta_action:5.3f}  return {r.test_return:8.1f}  "
        f"falls {r.falls}/{r.test_episodes}\n"
        f"{'':7s} best eval at {r.best_step:7d}:   "
        f"distance {r.best_distance_m:+6.2f} ± {r.best_distance_std_m:4.2f} m  "
        f"|Δa| {r.best_mean_abs_delta_action:5.3f}  falls {r.best_falls}/{r.test_episodes}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["r-td3", "td3"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--warmup-steps", type=int, default=None, help="default: trainer's")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--test-episodes", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=1, help="runs trained in parallel")
    parser.add_argument("--out", default="runs/bench-learning-quadruped")
    parser.add_argument(
        "--matmul-precision",
        choices=["float32", "bfloat16"],
        default="float32",
        help="TD3 family: hidden layers' products in bfloat16 (the trainer's option)",
    )
    parser.add_argument(
        "--reuse", action="store_true", help="test runs already in --out instead of training"
    )
    args = parser.parse_args()
    Path(args.out).mkdir(parents=True, exist_ok=True)

    jobs = [(algo, seed) for algo in args.algos for seed in args.seeds]
    results: list[RunResult] = []
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            futures = [pool.submit(run_one, algo, seed, args) for algo, seed in jobs]
            for future in futures:
                results.append(future.result())
                print(_row(results[-1]), flush=True)
    else:
        for algo, seed in jobs:
            results.append(run_one(algo, seed, args))
            print(_row(results[-1]), flush=True)

    print(f"\nquadruped, {args.steps} steps per run, {args.test_episodes} test episodes each")
    summary: dict[str, dict[str, float]] = {}
    for algo in args.algos:
        mine = [r for r in results if r.algo == algo]
        distances = [r.distance_m for r in mine]
        best_distances = [r.best_distance_m for r in mine]
        summary[algo] = {
            "distance_m": float(np.mean(distances)),
            "distance_std_over_seeds_m": float(np.std(distances)),
            "mean_abs_delta_action": float(np.mean([r.mean_abs_delta_action for r in mine])),
            "falls": float(sum(r.falls for r in mine)),
            "best_distance_m": float(np.mean(best_distances)),
            "best_distance_std_over_seeds_m": float(np.std(best_distances)),
            "best_falls": float(sum(r.best_falls for r in mine)),
        }
        s = summary[algo]
        print(
            f"{algo:7s} final policy: distance {s['distance_m']:+6.2f} ± "
            f"{s['distance_std_over_seeds_m']:4.2f} m over {len(mine)} seeds  "
            f"|Δa| {s['mean_abs_delta_action']:5.3f}  falls {int(s['falls'])}\n"
            f"{algo:7s} best policy:  distance {s['best_distance_m']:+6.2f} ± "
            f"{s['best_distance_std_over_seeds_m']:4.2f} m  falls {int(s['best_falls'])}"
        )
    if "r-td3" in summary and "td3" in summary:
        for which, key in (("final", "distance_m"), ("best", "best_distance_m")):
            r, t = summary["r-td3"][key], summary["td3"][key]
            verdict = "met" if r >= 1.0 and r > t else "NOT met"
            print(
                f"target (R-TD3 >= 1 m per episode and beats TD3), {which} policies: "
                f"{verdict} (R-TD3 {r:+.2f} m, TD3 {t:+.2f} m)"
            )
    out = Path(args.out) / f"summary-{'-'.join(args.algos)}.json"
    payload = {
        "steps": args.steps,
        "runs": [asdict(r) for r in results],
        "summary": summary,
    }
    out.write_text(json.dumps(payload, indent=2))
    print("wrote", out)


if __name__ == "__main__":
    main()
