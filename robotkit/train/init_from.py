"""``--init-from``: a new run whose networks start where another run's checkpoint left them.

A policy trained on the twin meets a robot (or a hardware-like twin) whose servo, link and
supply differ from the twin's. Rather than learn again from random weights,
``robotkit train ROBOT --init-from RUN --device D`` fine-tunes: the new run starts from RUN's
checkpoint, with its actor, its critics and their target networks, the optimisers' state and
(R-/RA- algorithms) its frozen encoder. What starts afresh:

- the replay is empty, or holds what ``--seed-replay`` names;
- steps count from 0, and the run has its own seed, metrics and checkpoints;
- the warm-up (``config.FINE_TUNE_WARMUP`` steps unless ``--warmup-steps`` is given) is
  played by the loaded policy with its exploration noise, not by random actions, so the
  first updates learn from the new device's answers to a policy that already works there,
  or nearly.

The fields that shape the networks (:data:`INHERITED_FIELDS`) are the source run's; one given
that differs is refused, in one line, before anything is written.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robotkit.train.config import TrainConfig
from robotkit.train.rundir import STEP_PREFIX, RunDir, check_checkpoint

INHERITED_FIELDS = (
    "algo",
    "hidden",
    "stack_k",
    "encoder_hidden",
    "encoder_layers",
    "recurrent_scale",
    "encoder_input_scale",
    "encoder_seed",
    "observation_norm",
    "feature_init",
    "fast_path",
)
"""TrainConfig fields that shape the networks or their stored layout: a fine-tuned run
takes them from its source."""


@dataclass(frozen=True)
class InitSource:
    """The run a fine-tuning run starts from, and the checkpoint it loads."""

    run: RunDir
    checkpoint: Path


def open_init_source(path: str | Path, robot: str) -> InitSource:
    """The run and checkpoint that ``path`` names: a run folder (its newest intact
    checkpoint) or one of its ``checkpoints/step_*`` folders. ValueError, naming the folder,
    if it is neither, holds no intact checkpoint or trains another robot."""
    folder = Path(path)
    if folder.parent.name == "checkpoints" and folder.name.startswith(STEP_PREFIX):
        run = RunDir.open(folder.parent.parent)
        check_checkpoint(folder)
        checkpoint: Path | None = folder
    else:
        run = RunDir.open(folder)
        checkpoint = run.intact_checkpoint()
    if checkpoint is None:
        raise ValueError(f"--init-from {folder}: the run has no checkpoint yet to start from")
    if run.config.robot != robot:
        raise ValueError(f"--init-from {folder} is a {run.config.robot} run, not {robot}")
    return InitSource(run, checkpoint)


def fine_tuning_fields(
    source: TrainConfig, given: Mapping[str, Any], option_names: Mapping[str, str]
) -> dict[str, Any]:
    """The TrainConfig fields a run started ``--init-from`` the run of ``source`` takes from
    it (those not ``given``); ValueError naming the first option
    ``given`` that differs from the source's."""
    fields: dict[str, Any] = {}
    for name in INHERITED_FIELDS:
        theirs = getattr(source, name)
        if name not in given:
            fields[name] = theirs
        elif _normalised(given[name]) != _normalised(theirs):
            option = option_names.get(name, "--" + name.replace("_", "-"))
            raise ValueError(
                f"{option} {_shown(given[name])} differs from the --init-from run's "
                f"{_shown(theirs)}: a fine-tuned run keeps its source's networks"
            )
    return fields


def check_fits(source: TrainConfig, config: TrainConfig) -> None:
    """ValueError naming the first network-shaping field where ``config`` (a script's,
    which did not go through :func:`fine_tuning_fields`) differs from ``source``."""
    for name in INHERITED_FIELDS:
        mine, theirs = getattr(config, name), getattr(source, name)
        if _normalised(mine) != _normalised(theirs):
            raise ValueError(
                f"{name} = {_shown(mine)} differs from the --init-from run's {_shown(theirs)}: "
                "a fine-tuned run keeps its source's networks"
            )


def _normalised(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def _shown(value: Any) -> str:
    if isinstance(value, list | tuple):
        return ",".join(str(part) for part in value)
    return str(value)
