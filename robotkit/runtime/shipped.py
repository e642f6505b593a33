"""Policies that ship inside the kit: ``robotkit run pendulum-r-td3`` (a name, not a path).

Each lives in ``robotkit/policies/<name>/``: the exported ``policy.onnx``, a ``card.json``
saying what it is, what it scored and the command that trained it, and the run's
``metrics.csv``. Loading checks that the files are there and that the card and the graph
agree (robot, algorithm, encoder hash), so a stale or half-copied policy gets an error
instead of running. Like the rest of :mod:`robotkit.runtime`, this never imports torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robotkit.atomic import read_json
from robotkit.runtime.policy import PolicyInfo, read_info

POLICIES_DIR = Path(__file__).resolve().parent.parent / "policies"
"""Where the shipped policies live (inside the package, so a wheel carries them)."""
CARD = "card.json"
ONNX = "policy.onnx"
METRICS = "metrics.csv"


class ShippedPolicyError(ValueError):
    """A shipped policy that is missing, incomplete or does not match its card."""


@dataclass(frozen=True)
class ShippedPolicy:
    """One shipped policy: its files and what its card records."""

    name: str
    directory: Path
    card: dict[str, Any]

    @property
    def onnx_path(self) -> Path:
        return self.directory / ONNX

    @property
    def robot(self) -> str:
        return str(self.card["robot"])

    @property
    def score(self) -> dict[str, Any]:
        """``mean``, ``std``, ``episodes``, ``seed`` and ``device`` of its recorded score."""
        score: dict[str, Any] = self.card["score"]
        return score

    @property
    def preset_scores(self) -> dict[str, dict[str, Any]]:
        """Its recorded score on each twin preset it was scored on (cards written before
        issue #27 hold the plain twin's only)."""
        scores: dict[str, dict[str, Any]] = self.card.get("presets", {})
        return scores

    def summary(self) -> str:
        score = self.score
        others = [
            f"{device} {preset['mean']:.1f}{_walked(preset)}"
            for device, preset in self.preset_scores.items()
            if device != score["device"]
        ]
        return (
            f"{self.name}: {self.card['algo']} for the {self.robot}, scored "
            f"{score['mean']:.1f} ± {score['std']:.1f}{_walked(score)} over "
            f"{score['episodes']} episodes on {score['device']} (seed {score['seed']})"
            + (f"; {', '.join(others)}" if others else "")
        )


def _walked(score: dict[str, Any]) -> str:
    """`` (5.93 m)``: the mean distance a quadruped's episodes walked; empty for a pendulum."""
    return f" ({score['mean_distance_m']:.2f} m)" if "mean_distance_m" in score else ""


def shipped_names(directory: Path = POLICIES_DIR) -> list[str]:
    """Names of the policies shipped in ``directory``."""
    if not directory.is_dir():
        return []
    return sorted(path.parent.name for path in directory.glob(f"*/{CARD}"))


def load_shipped(name: str, directory: Path = POLICIES_DIR) -> ShippedPolicy:
    """The shipped policy called ``name``, checked: :class:`ShippedPolicyError` names what
    is wrong (an unknown name lists the known ones)."""
    folder = directory / name
    if not (folder / CARD).is_file():
        known = ", ".join(shipped_names(directory)) or "none"
        raise ShippedPolicyError(f"no shipped policy {name!r} (shipped: {known})")
    try:
        card = read_json(folder / CARD)
    except ValueError as error:
        raise ShippedPolicyError(f"shipped policy {name!r}: {error}") from None
    missing = [file for file in (ONNX, METRICS) if not (folder / file).is_file()]
    if missing:
        raise ShippedPolicyError(
            f"shipped policy {name!r} is incomplete: {', '.join(missing)} missing"
        )
    policy = ShippedPolicy(name, folder, card)
    _check_card(policy, read_info(policy.onnx_path))
    return policy


def _check_card(policy: ShippedPolicy, info: PolicyInfo) -> None:
    recorded = {
        "robot": info.robot,
        "algo": info.algo,
        "encoder_hash": info.metadata.get("encoder_hash", ""),
    }
    stale = [
        f"{key} {policy.card.get(key)!r} on the card, {value!r} in {ONNX}"
        for key, value in recorded.items()
        if policy.card.get(key) != value
    ]
    if stale:
        raise ShippedPolicyError(f"shipped policy {policy.name!r} is stale: " + "; ".join(stale))
