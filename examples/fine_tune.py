"""Fine-tune a twin-trained run on another device: train on the twin, then go on from its
checkpoint on a hardware-like twin (a real board's URL works the same way).

The second run starts with the first one's actor, critics, optimiser state and GRU encoder;
its replay starts empty and its warm-up is played by the loaded policy, not at random.
On the command line: ``robotkit train pendulum --init-from runs/a --device twin://hardware``::

    python examples/fine_tune.py [--steps 3000] [--tune-steps 2000] [--device twin://hardware]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from robotkit.train import TrainConfig, loop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3_000, help="steps on the twin")
    parser.add_argument("--tune-steps", type=int, default=2_000, help="steps on --device")
    parser.add_argument("--device", default="twin://hardware")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp())
    on_twin = TrainConfig(algo="r-td3", steps=args.steps, warmup_steps=500, eval_interval=1000)
    twin_run = loop.Trainer(on_twin, work / "twin").run_training()
    print(f"on the twin: {twin_run.steps:,} steps, last evaluation {twin_run.last_eval_mean:.1f}")
    fine_tuning = TrainConfig(
        algo="r-td3",
        steps=args.tune_steps,
        device=args.device,
        warmup_steps=500,
        eval_interval=1000,
        init_from=str(work / "twin"),
    )
    tuned = loop.Trainer(fine_tuning, work / "tuned")
    print(f"fine-tuning on {args.device} from {tuned.config.init_from}")
    result = tuned.run_training()
    print(f"on {args.device}: {result.steps:,} steps, last evaluation {result.last_eval_mean:.1f}")


if __name__ == "__main__":
    main()
