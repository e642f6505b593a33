"""Start a run's replay with a controller's transitions (the paper seeds 100k of them).

The swing-up controller here (cheap to run); ``--policy mpc`` gives the planner's, at about
50-200 ms of planning a step. The run encodes the recorded observations with its own GRU,
so the same folder seeds td3, r-td3 and stack-td3::

    python examples/seed_from_planner.py [--episodes 4] [--steps 3000]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from robotkit.rollout import RolloutPolicy, run_rollout
from robotkit.train import TrainConfig, loop
from robotkit.transitions import TransitionRecorder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--steps", type=int, default=3_000)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp())
    meta = {"robot": "pendulum", "device": "twin", "policy": "swing-up", "discrete": False}
    recorder = TransitionRecorder(work / "swing-up", {**meta, "seed": 0})
    policy = RolloutPolicy.parse("swing-up")
    for result in run_rollout("pendulum", policy, args.episodes, seed=0, recorder=recorder):
        print(f"recorded episode {result.episode}: return {result.episode_return:8.1f}")
    config = TrainConfig(
        algo="r-td3", steps=args.steps, warmup_steps=500, seed_replay=str(work / "swing-up")
    )
    trainer = loop.Trainer(config, work / "run")
    print(f"the r-td3 run starts with {trainer.replay.transitions:,} transitions in replay")
    result = trainer.run_training()
    print(f"after {result.steps:,} steps: {trainer.replay.transitions:,} transitions")


if __name__ == "__main__":
    main()
