"""Put a trained run's policy into the kit: ``robotkit export RUN --ship NAME``.

Exports the run's policy to ``robotkit/policies/NAME/policy.onnx``, scores it with
onnxruntime (no torch) over ten episodes seeded as the run's evaluations are, on the twin
and on every other preset, and writes ``card.json`` (robot, algorithm, encoder hash, the
scores, the run's config and the command that trained it) and a copy of the run's
``metrics.csv`` beside it.

The twin's score is on the episodes a ``best`` checkpoint was chosen on, so it flatters the
policy; the other presets' are episodes the run never saw (issue #27: a shipped policy says
what it does on hardware-like twins, not only on the one it was trained on).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from robotkit.export.onnx_export import export_run
from robotkit.rollout import score_episodes
from robotkit.runtime.shipped import (
    CARD,
    METRICS,
    ONNX,
    POLICIES_DIR,
    ShippedPolicy,
    load_shipped,
)
from robotkit.train.config import NO_SEED
from robotkit.train.episodes import EVAL_SEED_OFFSET
from robotkit.train.rundir import RunDir

SCORE_EPISODES = 10
SCORED_DEVICES = ("twin", "twin://ideal", "twin://hardware", "twin://randomized")
"""Where a shipped policy is scored: the plain twin (its ``score``) and every preset."""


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
    scores = {device: _score(staging / ONNX, seed, device) for device in SCORED_DEVICES}
    config = json.loads(run.config.to_json())
    card = {
        "name": name,
        "robot": result.info.robot,
        "algo": result.info.algo,
        "encoder_hash": result.info.metadata.get("encoder_hash", ""),
        "checkpoint": checkpoint,
        "score": scores["twin"],
        "presets": scores,
        "trained_with": trained_with(config),
        "config": config,
    }
    (staging / CARD).write_text(json.dumps(card, indent=2) + "\n")
    shutil.copyfile(run.path / "metrics.csv", staging / METRICS)
    shutil.rmtree(folder, ignore_errors=True)
    staging.rename(folder)
    return load_shipped(name, directory)  # what was written loads and matches its card


def _score(policy_path: Path, seed: int, device: str) -> dict[str, object]:
    """Ten episodes on ``device``: returns, and the quadruped's distance walked in each."""
    episodes = score_episodes(policy_path, seed, device=device, episodes=SCORE_EPISODES)
    returns = [episode.episode_return for episode in episodes]
    score: dict[str, object] = {
        "mean": float(np.mean(returns)),
        "std": float(np.std(returns)),
        "episodes": len(returns),
        "seed": seed,
        "device": device,
        "returns": [round(value, 3) for value in returns],
    }
    distances = [episode.distance_m for episode in episodes if episode.distance_m is not None]
    if distances:
        score["distances_m"] = [round(value, 3) for value in distances]
        score["mean_distance_m"] = float(np.mean(distances))
    return score


def trained_with(config: dict[str, object]) -> str:
    """The ``robotkit train`` command of a run's ``config``: robot, algorithm, seed and
    steps, the device and replay seeding wherever they are not the plain twin's empty
    replay, and the checkpoint a fine-tuned run started from (written out even where they
    are the defaults, so the line still holds if a default changes)."""
    command = (
        f"robotkit train {config['robot']} --algo {config['algo']} --seed {config['seed']} "
        f"--steps {config['steps']}"
    )
    if config.get("device", "twin") != "twin":
        command += f" --device {config['device']}"
    if config.get("seed_replay") not in (None, NO_SEED):
        command += f" --seed-replay {config['seed_replay']}"
    if config.get("init_from"):
        command += f" --init-from {config['init_from']}"
    return command
