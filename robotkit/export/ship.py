"""Put a trained run's policy into the kit: ``robotkit export RUN --ship NAME``.

Exports the run's policy to ``robotkit/policies/NAME/policy.onnx``, scores it with
onnxruntime (no torch) over ten twin episodes seeded as the run's evaluations are, and
writes ``card.json`` (robot, algorithm, encoder hash, the score, the run's config and the
command that trained it) and a copy of the run's ``metrics.csv`` beside it.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from robotkit.export.onnx_export import export_run
from robotkit.rollout import score_policy
from robotkit.runtime.shipped import (
    CARD,
    METRICS,
    ONNX,
    POLICIES_DIR,
    ShippedPolicy,
    load_shipped,
)
from robotkit.train.episodes import EVAL_SEED_OFFSET
from robotkit.train.rundir import RunDir

SCORE_EPISODES = 10


def ship_run(
    run_dir: Path, name: str, checkpoint: str = "best", directory: Path = POLICIES_DIR
) -> ShippedPolicy:
    """Ship ``run_dir``'s ``checkpoint`` policy as ``name``; returns it, as loaded back."""
    run = RunDir.open(run_dir)
    folder = directory / name
    staging = directory / f".{name}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    result = export_run(run_dir, staging / ONNX, checkpoint=checkpoint)
    seed = run.config.seed + EVAL_SEED_OFFSET
    returns = score_policy(staging / ONNX, seed, episodes=SCORE_EPISODES)
    config = json.loads(run.config.to_json())
    card = {
        "name": name,
        "robot": result.info.robot,
        "algo": result.info.algo,
        "encoder_hash": result.info.metadata.get("encoder_hash", ""),
        "checkpoint": checkpoint,
        "score": {
            "mean": float(np.mean(returns)),
            "std": float(np.std(returns)),
            "episodes": len(returns),
            "seed": seed,
            "device": "twin",
            "returns": [round(value, 3) for value in returns],
        },
        "trained_with": (
            f"robotkit train {config['robot']} --algo {config['algo']} --seed {config['seed']} "
            f"--steps {config['steps']}"
        ),
        "config": config,
    }
    (staging / CARD).write_text(json.dumps(card, indent=2) + "\n")
    shutil.copyfile(run.path / "metrics.csv", staging / METRICS)
    shutil.rmtree(folder, ignore_errors=True)
    staging.rename(folder)
    return load_shipped(name, directory)  # what was written loads and matches its card
