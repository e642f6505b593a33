"""``robotkit tune``: an Optuna search over trainer options (``robotkit.train.tune``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from robotkit.cli.params import RobotName, need_torch
from robotkit.errors import first_line

if TYPE_CHECKING:
    from robotkit.train.tune import TuneSpec


@click.command()
@click.argument("robot", type=RobotName())
@click.option("--algo", default="r-td3", show_default=True)
@click.option(
    "--param",
    "params",
    multiple=True,
    required=True,
    metavar="OPTION=RANGE",
    help="A trainer option to search: learning-rate=log:1e-4:1e-3, tau=0.002:0.02, "
    "n-step=int:1:8 or exploration-noise=gaussian,pink (repeatable).",
)
@click.option(
    "--option",
    "options",
    multiple=True,
    metavar="OPTION=VALUE",
    help="A trainer option every trial gets, e.g. --option warmup-steps=5000.",
)
@click.option("--trials", type=click.IntRange(min=1), default=20, show_default=True)
@click.option("--steps", type=click.IntRange(min=1), default=50_000, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Every trial's, and TPE's.")
@click.option(
    "--pruner",
    type=click.Choice(["median", "none"]),
    default="median",
    show_default=True,
    help="Stop a trial worse than the median of earlier ones at the same step (from the "
    "sixth trial, after a third of its steps).",
)
@click.option(
    "--prune-below",
    type=float,
    default=None,
    help="Also stop a trial whose evaluation falls below this return.",
)
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True)
@click.option(
    "--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Study folder."
)
def tune(
    robot: str,
    algo: str,
    params: tuple[str, ...],
    options: tuple[str, ...],
    trials: int,
    steps: int,
    seed: int,
    pruner: str,
    prune_below: float | None,
    jobs: int,
    out: Path,
) -> None:
    """Search trainer options for ROBOT with Optuna's TPE sampler: --trials runs of --steps
    each in --out (study.db and a run directory per trial), evaluations reported as they
    come, hopeless trials pruned; then the trials, best first.

    A trial's value is the mean of its last 3 evaluations. Rerun the same command to go on:
    finished trials count, a trial cut short resumes from its checkpoint."""
    need_torch()
    from robotkit.cli.train import Interrupted
    from robotkit.train.sweep import parse_option
    from robotkit.train.tune import Param, TuneSpec, run_study, study_table

    try:
        spec = TuneSpec(
            robot=robot, algo=algo, steps=steps, trials=trials, seed=seed,
            params=tuple(Param.parse(text) for text in params),
            options=dict(parse_option(text) for text in options),
            pruner=pruner, prune_below=prune_below,
        )  # fmt: skip
        _check_options(spec, out)
        _check_evaluations(spec)
        study = run_study(spec, out, say=lambda line: click.echo(line, err=True), jobs=jobs)
    except KeyboardInterrupt as interrupt:
        raise Interrupted(
            "interrupted; the running trial saved a checkpoint: rerun the same command to "
            "go on with the study"
        ) from interrupt
    except (ValueError, OSError, ImportError) as error:
        raise click.ClickException(first_line(error)) from error
    for line in study_table(study):
        click.echo(line)


def _check_options(spec: TuneSpec, out: Path) -> None:
    """One trial's command, each --param at an example value, checked as train checks it
    (``--dry-run``) before any trial: a misspelt option or value is one line."""
    from robotkit.cli.train import train

    example = {param.name: param.example() for param in spec.params}
    arguments = spec.command(example, out / "check", resume=False)[4:]  # after "robotkit train"
    try:
        train.main([*arguments, "--dry-run"], prog_name="robotkit train", standalone_mode=False)
    except click.ClickException as error:
        raise click.ClickException(f"{error.format_message()}; no trial was started") from error


def _check_evaluations(spec: TuneSpec) -> None:
    """A trial shorter than one evaluation interval would have no value to report."""
    from robotkit.train.config import TrainConfig

    interval = int(spec.options.get("eval-interval", TrainConfig.eval_interval))
    if spec.steps < interval:
        raise ValueError(
            f"--steps {spec.steps:,} is shorter than the evaluation interval ({interval:,}): "
            "a trial would have no evaluation to be judged by; give more --steps or "
            "--option eval-interval=N"
        )
