"""Search trainer options with Optuna: a small study of real training runs.

The same as ``robotkit tune pendulum --algo td3 --param learning-rate=log:1e-4:1e-3
--param n-step=1,3 --trials 4 --steps 4000 --out runs/tune-example``; a real search uses
50k-200k steps a trial and 20 or more trials (``docs/training.md``)::

    python examples/tune.py [--trials 4] [--steps 4000]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from robotkit.train.tune import Param, TuneSpec, run_study, study_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--steps", type=int, default=4_000)
    args = parser.parse_args()
    spec = TuneSpec(
        robot="pendulum",
        algo="td3",
        steps=args.steps,
        trials=args.trials,
        params=(Param.parse("learning-rate=log:1e-4:1e-3"), Param.parse("n-step=1,3")),
        options={"eval-interval": str(args.steps // 4), "eval-episodes": "2"},
    )
    out = Path(tempfile.mkdtemp()) / "study"
    study = run_study(spec, out, say=print)
    print("\n".join(study_table(study)))
    print(f"best: {study.best_trial.params} -> {study.best_value:.1f}; runs in {out}")


if __name__ == "__main__":
    main()
