"""The sampling planner as a bound on a twin preset: what a controller that knows the model
scores there, with more search than ``robotkit rollout --policy mpc`` spends.

    python bench/planner_bound.py --device twin://hardware --seeds 100 101 102 --clairvoyant
    python bench/planner_bound.py --device twin://hardware --seeds 100 --clairvoyant \\
        --samples 96 --iterations 3 --horizon 40 --jobs 2

Each seed is one ``robotkit rollout pendulum --policy mpc`` of ``--episodes`` episodes (the
first reset seeded, the rest chained, as the kit's evaluations are), with the planner's
search settings (``robotkit.control.mpc.MpcDesign``) as given. ``--clairvoyant`` plans on
the twin's exact state, its future latencies and the episode's drawn model (the sag): the
bound a learned policy is held to. Prints one row per seed and the mean over all episodes;
``--out FILE.json`` keeps the per-episode returns. Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from robotkit.control.mpc import MpcDesign
from robotkit.robots.pendulum import PENDULUM
from robotkit.rollout import PlanningTime, RolloutPolicy, run_rollout


def one_seed(device: str, seed: int, episodes: int, clairvoyant: bool, design: MpcDesign) -> dict:
    """The planner's episodes from ``seed`` on ``device``: returns, upright steps, timing."""
    policy = RolloutPolicy("mpc", clairvoyant=clairvoyant, planner_design=design)
    began = time.perf_counter()
    results = list(run_rollout("pendulum", policy, episodes, seed=seed, device=device))
    planning = PlanningTime.of(results, PENDULUM.control_period_s)
    return {
        "seed": seed,
        "returns": [round(result.episode_return, 2) for result in results],
        "upright_from": [result.upright_from for result in results],
        "planning_ms_mean": round(1e3 * planning.mean_s, 1) if planning else None,
        "wall_s": round(time.perf_counter() - began, 1),
    }


def design_from(args: argparse.Namespace) -> MpcDesign:
    changes: dict[str, Any] = {
        "samples": args.samples,
        "iterations": args.iterations,
        "horizon_periods": args.horizon,
        "elites": args.elites,
    }
    return dataclasses.replace(MpcDesign(), **{k: v for k, v in changes.items() if v is not None})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="twin://hardware")
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--clairvoyant", action="store_true")
    parser.add_argument("--samples", type=int, help="plans per CEM iteration (default 48)")
    parser.add_argument("--iterations", type=int, help="CEM iterations per period (default 2)")
    parser.add_argument("--horizon", type=int, help="periods each plan looks ahead (default 30)")
    parser.add_argument("--elites", type=int, help="elite plans per iteration (default 6)")
    parser.add_argument("--jobs", type=int, default=1, help="seeds planned at once")
    parser.add_argument("--out", type=Path, help="write the figures to this JSON file")
    args = parser.parse_args()
    design = design_from(args)
    knows = "clairvoyant" if args.clairvoyant else "from the board's state"
    print(
        f"planner on {args.device} ({knows}): samples {design.samples}, iterations "
        f"{design.iterations}, horizon {design.horizon_periods}, elites {design.elites}"
    )
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = [
            pool.submit(one_seed, args.device, seed, args.episodes, args.clairvoyant, design)
            for seed in args.seeds
        ]
        rows = [future.result() for future in futures]
    print("| seed | mean ± std | upright from (per episode) | planning ms/step |")
    print("|---|---|---|---|")
    for row in rows:
        returns = np.array(row["returns"])
        print(
            f"| {row['seed']} | {returns.mean():.1f} ± {returns.std():.1f} | "
            f"{' '.join(str(u) for u in row['upright_from'])} | {row['planning_ms_mean']} |"
        )
    every = np.concatenate([row["returns"] for row in rows])
    print(f"all {len(every)} episodes: {every.mean():.1f} ± {every.std():.1f}")
    if args.out:
        record = {
            "device": args.device,
            "clairvoyant": args.clairvoyant,
            "design": dataclasses.asdict(design),
            "seeds": rows,
            "mean": round(float(every.mean()), 1),
        }
        args.out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
