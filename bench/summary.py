"""A learning run's small summary: what bench/ commits of each run, since run folders do
not survive a new machine. One JSON object per run: the learner, the seed, the final and
best evaluation, the first step an evaluation reached a threshold, and the evaluation
curve as ``[step, mean, std]`` rows (std NaN where the run's metrics keep only the mean)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def summary_record(
    learner: str,
    seed: int,
    evaluations: list[tuple[int, float, float]],
    threshold: float,
    **extra: Any,
) -> dict[str, Any]:
    """The summary of one run; ``extra`` adds fields (its device, its trainer options)."""
    means = [mean for _, mean, _ in evaluations]
    reached = [step for step, mean, _ in evaluations if mean >= threshold]
    return {
        "learner": learner,
        "seed": seed,
        **extra,
        "final": means[-1] if means else math.nan,
        "best": max(means) if means else math.nan,
        "steps_to_threshold": reached[0] if reached else None,
        "threshold": threshold,
        "evaluations": [[step, round(mean, 2), round(std, 2)] for step, mean, std in evaluations],
    }


def write_summary(path: Path, record: dict[str, Any]) -> None:
    """Write ``record`` as ``path`` (its folder made), one field per line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")
