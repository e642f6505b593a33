"""TD3's target actor (the Polyak average of the actor, τ per step) against the actor it
averages, on the same checkpoints and episodes: whether acting with an averaged actor (an
"EMA actor") would lift a run's final policy.

    python bench/target_actor.py RUN [RUN ...] --checkpoint latest --episodes 30

For each run (TD3 family), the checkpoint's actor and the target actor saved beside it in
``agent.pt`` are each evaluated without exploration on the same ``--episodes`` episodes (the
first reset seeded with the run's seed + 100, as its evaluations are). Prints a row per
run, then the mean over runs and how many runs the target actor was ahead on; ``--out
FILE.json`` keeps the rows. Prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

from robotkit.agents.policy import TorchPolicy
from robotkit.agents.registry import get_algo
from robotkit.train.episodes import EVAL_SEED_OFFSET, evaluate, make_env
from robotkit.train.rundir import RunDir


def with_target_actor(run: RunDir, folder: Path) -> TorchPolicy:
    """The run's policy with the actor weights of the target actor saved in ``folder``."""
    policy_state, agent_state, _ = run.load_checkpoint(folder)
    target = agent_state["agent"]["target_actor"]
    policy = run.build_policy()
    policy.load_state_dict({**policy_state, **{f"actor.{k}": v for k, v in target.items()}})
    policy.eval()
    policy.requires_grad_(False)
    return policy


def mean_return(run: RunDir, policy: TorchPolicy, episodes: int) -> tuple[float, float]:
    """Mean and std of ``episodes`` deterministic returns on the run's own device."""
    env = make_env(run.config)
    try:
        mean, std, _ = evaluate(policy, env, episodes, run.config.seed + EVAL_SEED_OFFSET)
    finally:
        env.close()
    return mean, std


def compare(path: Path, checkpoint: str, episodes: int) -> dict[str, Any]:
    """One run's row: its actor's and its target actor's mean ± std."""
    run = RunDir.open(path)
    if get_algo(run.config.algo).family != "td3":
        raise SystemExit(f"{path}: {run.config.algo} is not of the TD3 family")
    folder = run.checkpoint_path(checkpoint)
    actor = mean_return(run, run.load_policy(checkpoint), episodes)
    target = mean_return(run, with_target_actor(run, folder), episodes)
    return {
        "run": str(path),
        "checkpoint": folder.name,
        "tau": run.config.tau,
        "actor": [round(actor[0], 1), round(actor[1], 1)],
        "target_actor": [round(target[0], 1), round(target[1], 1)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--checkpoint", default="latest", help="latest or a step_... folder")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    print(f"{'run':<40} {'tau':>6} {'actor':>16} {'target actor':>16}")
    for path in args.runs:
        row = compare(path, args.checkpoint, args.episodes)
        rows.append(row)
        actor, target = row["actor"], row["target_actor"]
        print(
            f"{path.name:<40} {row['tau']:>6.4f} {actor[0]:>8.1f} ± {actor[1]:<5.1f} "
            f"{target[0]:>8.1f} ± {target[1]:<5.1f}"
        )
    actors = [row["actor"][0] for row in rows]
    targets = [row["target_actor"][0] for row in rows]
    ahead = sum(t > a for a, t in zip(actors, targets, strict=True))
    print(
        f"mean over {len(rows)} runs: actor {statistics.fmean(actors):.1f}, target actor "
        f"{statistics.fmean(targets):.1f}; the target actor ahead on {ahead} of {len(rows)}"
    )
    if args.out is not None:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
