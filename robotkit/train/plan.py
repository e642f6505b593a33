"""A run planned once: the resolved config, its run directory, and a resume checked.

``robotkit train`` parses its options into TrainConfig fields and calls
:func:`plan_from_options`; a script with a TrainConfig calls :func:`plan_run` (``train`` and
``Trainer`` do). Either way the config is resolved and a resume checked here, once, and
nothing is written until :meth:`RunPlan.open` (so ``--dry-run`` writes nothing).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robotkit.agents.registry import ALGORITHMS, get_algo
from robotkit.envs import env_id_for
from robotkit.robots import get_robot
from robotkit.train.config import RESUMABLE_FIELDS, TrainConfig
from robotkit.train.config_file import read_config_file
from robotkit.train.init_from import (
    check_fits,
    fine_tuning_fields,
    init_source_run,
    open_init_source,
)
from robotkit.train.rundir import RunDir

NOT_CHANGED_BY_A_RESUME = frozenset({"robot", "algo"})
"""Fields a resume does not compare with the run's: ``RunDir.check_matches`` names them."""


@dataclass(frozen=True)
class RunPlan:
    """A run about to start or continue."""

    config: TrainConfig
    """The resolved config (a resumed run's own, with :data:`RESUMABLE_FIELDS` changed)."""
    run_dir: Path
    resume: bool
    resumed: RunDir | None = dataclasses.field(default=None, repr=False, compare=False)
    """The resumed run's directory, as the plan opened and checked it."""

    def open(self) -> RunDir:
        """The run directory: created with the config (a new run; an error if it holds
        one already), or the resumed one with the config of this session recorded."""
        if not self.resume:
            return RunDir.create(self.run_dir, self.config)
        run = self.resumed or RunDir.open(self.run_dir)
        run.write_config(self.config)
        return run

    def short_run_warnings(self) -> list[str]:
        """What a run this short will not do: learn, record an episode, an evaluation."""
        config = self.config
        episode = get_robot(config.robot).max_episode_steps
        warnings = []
        assert config.warmup_steps is not None and config.batch_size is not None
        learning_starts = max(config.warmup_steps, config.batch_size)
        if config.steps <= learning_starts:
            played = "" if config.init_from else "random "
            warnings.append(
                f"{config.steps:,} steps end inside the {learning_starts:,}-step {played}"
                "warm-up: no gradient update will be made; lower --warmup-steps or raise --steps"
            )
        if config.steps < episode:
            warnings.append(
                f"{config.steps:,} steps is less than one {episode}-step episode: no episode "
                "return will be recorded"
            )
        if config.steps < config.eval_interval:
            warnings.append(
                f"{config.steps:,} steps is less than the evaluation interval "
                f"({config.eval_interval:,}): no evaluation, and no best policy, will be "
                "recorded"
            )
        return warnings


def plan_run(config: TrainConfig, run_dir: Path, resume: bool = False) -> RunPlan:
    """The plan of ``config`` in ``run_dir``: resolved for a new run; for a resumed one the
    run's stored config, with :data:`RESUMABLE_FIELDS` taken from ``config`` (the rest of
    ``config`` is not looked at)."""
    if resume:
        run = RunDir.open(run_dir)
        run.check_matches(config.robot, config.algo)
        return RunPlan(run.config.resumed_with(config), run.path, True, run)
    resolved = config.resolved()
    if resolved.init_from is not None:
        source = open_init_source(resolved.init_from, resolved.robot)
        check_fits(source.run.config, resolved)
        resolved = dataclasses.replace(resolved, init_from=str(source.checkpoint.resolve()))
    get_robot(resolved.robot)
    env_id_for(resolved.robot, discrete=get_algo(resolved.algo).discrete)
    return RunPlan(resolved, Path(run_dir), False)


def plan_from_options(
    robot: str,
    given: Mapping[str, Any],
    run_dir: Path | None = None,
    resume: bool = False,
    config_file: Path | None = None,
    discrete: bool = False,
    option_names: Mapping[str, str] | None = None,
) -> RunPlan:
    """The plan of a command line: ``given`` holds the TrainConfig fields it set (``None``
    for an option left out counts as not given). A new run takes the rest from
    ``config_file`` and the defaults, and its run directory defaults to
    ``runs/TASK-ALGO-seedN-TIME``; a resume refuses a field that differs from the run's
    (``option_names`` names each field's option in that message, ``--field-name`` if not).
    ValueError for every mistake, in one line."""
    given = {name: value for name, value in given.items() if value is not None}
    names = dict(option_names or {})
    if resume:
        if run_dir is None:
            raise ValueError("--resume needs --run-dir")
        if config_file is not None:
            raise ValueError("--config sets up a new run; --resume goes on with the run's own")
        return _plan_resume(RunDir.open(run_dir), robot, given, names)
    from_file = read_config_file(config_file, robot) if config_file else {}
    fields = {**from_file, **given}
    if fields.get("init_from") is not None:
        source = init_source_run(fields["init_from"], robot)  # plan_run checks its checkpoint
        fields = {**fine_tuning_fields(source.config, fields, names), **fields}
    config = TrainConfig(robot=robot, **fields)
    if discrete and not get_algo(config.algo).discrete:
        raise ValueError(
            f"{config.algo} needs continuous actions; on the discrete env use "
            + " or ".join(a for a, i in ALGORITHMS.items() if i.discrete)
        )
    if run_dir is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        task = robot.replace(":", "-").replace("/", "-")
        run_dir = Path("runs") / f"{task}-{config.algo}-seed{config.seed}-{stamp}"
    return plan_run(config, run_dir)


def _plan_resume(
    run: RunDir, robot: str, given: Mapping[str, Any], names: Mapping[str, str]
) -> RunPlan:
    """The plan of resuming ``run`` with the fields ``given``."""
    stored = run.config
    run.check_matches(robot, given.get("algo", stored.algo))
    _refuse_changes(stored, given, names)
    changes = {name: given.get(name, getattr(stored, name)) for name in RESUMABLE_FIELDS}
    # --compile left out is auto again: decided anew for this session
    changes["compile_update"] = given.get("compile_update")
    resolved = stored.resumed_with(dataclasses.replace(stored, **changes))
    return RunPlan(resolved, run.path, True, run)


def _option(name: str, names: Mapping[str, str]) -> str:
    return names.get(name, "--" + name.replace("_", "-"))


def _refuse_changes(
    stored: TrainConfig, given: Mapping[str, Any], names: Mapping[str, str]
) -> None:
    """ValueError naming the options in ``given`` whose value differs from the run's
    ``stored`` config: the same command line with --resume added is fine."""
    fixed = set(given) - set(RESUMABLE_FIELDS) - NOT_CHANGED_BY_A_RESUME
    changed = {
        _option(name, names): f"{name}={getattr(stored, name)!r}"
        for name in sorted(fixed, key=list(given).index)
        if given[name] != getattr(stored, name)
    }
    if changed:
        may = [_option(name, names) for name in RESUMABLE_FIELDS]
        raise ValueError(
            f"{', '.join(changed)} cannot change on --resume (the run has "
            f"{', '.join(changed.values())}; only {', '.join(may[:-1])} and {may[-1]} may "
            "change)"
        )


__all__ = ["RunPlan", "plan_from_options", "plan_run"]
