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

``--discrete-steps FAST SLOW`` plans the discrete twin with the five actions' command steps
set to (−FAST, −SLOW, 0, SLOW, FAST) in this process's pendulum spec, twin and planner alike
(the kit's are 0.5 and 0.1 since protocol version 3, ``PENDULUM.discrete_actions``; 0.2 and
0.05 before): an experiment on the action set.

    python bench/planner_bound.py --device twin --seeds 100 --episodes 5 --discrete-steps 0.5 0.1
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


def use_discrete_steps(fast: float, slow: float) -> None:
    """Give the five discrete actions the command steps (−fast, −slow, 0, slow, fast), in the
    pendulum spec (the twin's MCU reads it) and the planner's copy of it."""
    actions = tuple(
        dataclasses.replace(action, command_delta=delta)
        for action, delta in zip(
            PENDULUM.discrete_actions, (-fast, -slow, 0.0, slow, fast), strict=True
        )
    )
    object.__setattr__(PENDULUM, "discrete_actions", actions)  # a frozen spec: this process only


def one_seed(
    device: str,
    seed: int,
    episodes: int,
    clairvoyant: bool,
    design: MpcDesign,
    discrete_steps: tuple[float, float] | None = None,
) -> dict:
    """The planner's episodes from ``seed`` on ``device``: returns, upright steps, timing."""
    if discrete_steps is not None:
        use_discrete_steps(*discrete_steps)
    policy = RolloutPolicy("mpc", clairvoyant=clairvoyant, planner_design=design)
    began = time.perf_counter()
    discrete = discrete_steps is not None
    results = list(
        run_rollout("pendulum", policy, episodes, seed=seed, device=device, discrete=discrete)
    )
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
    parser.add_argument(
        "--discrete-steps",
        type=float,
        nargs=2,
        metavar=("FAST", "SLOW"),
        help="plan the discrete twin with these command steps (the kit's: 0.5 0.1)",
    )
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
            pool.submit(
                one_seed,
                args.device,
                seed,
                args.episodes,
                args.clairvoyant,
                design,
                tuple(args.discrete_steps) if args.discrete_steps else None,
            )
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
            "discrete_steps": args.discrete_steps,
            "seeds": rows,
            "mean": round(float(every.mean()), 1),
        }
        args.out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
