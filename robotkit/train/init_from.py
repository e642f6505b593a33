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


def init_source_run(path: str | Path, robot: str) -> RunDir:
    """The run that ``path`` names (a run folder, or one of its ``checkpoints/step_*``
    folders), its checkpoints not read; ValueError, naming the folder, if it is no run or
    trains another robot."""
    folder = Path(path)
    run = RunDir.open(folder.parent.parent if _is_checkpoint(folder) else folder)
    if run.config.robot != robot:
        raise ValueError(f"--init-from {folder} is a {run.config.robot} run, not {robot}")
    return run


def open_init_source(path: str | Path, robot: str) -> InitSource:
    """The run and the checkpoint that ``path`` names: a run folder's newest intact
    checkpoint, or the ``checkpoints/step_*`` folder itself, checked (its files hashed:
    once, when the run is planned). ValueError, naming the folder, if it is no run, trains
    another robot or holds no intact checkpoint."""
    folder = Path(path)
    run = init_source_run(folder, robot)
    if _is_checkpoint(folder):
        check_checkpoint(folder)
        checkpoint: Path | None = folder
    else:
        checkpoint = run.intact_checkpoint()
    if checkpoint is None:
        raise ValueError(f"--init-from {folder}: the run has no checkpoint yet to start from")
    return InitSource(run, checkpoint)


def _is_checkpoint(folder: Path) -> bool:
    return folder.parent.name == "checkpoints" and folder.name.startswith(STEP_PREFIX)


def fine_tuning_fields(
    source: TrainConfig, given: Mapping[str, Any], option_names: Mapping[str, str]
) -> dict[str, Any]:
    """The TrainConfig fields a run started ``--init-from`` the run of ``source`` takes from
    it (those not ``given``); ValueError naming the first option ``given`` that differs
    from the source's (``option_names``: field → how the message names it)."""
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
    shaping = {name: getattr(config, name) for name in INHERITED_FIELDS}
    fine_tuning_fields(source, shaping, {name: f"{name} =" for name in INHERITED_FIELDS})


def _normalised(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def _shown(value: Any) -> str:
    if isinstance(value, list | tuple):
        return ",".join(str(part) for part in value)
    return str(value)
