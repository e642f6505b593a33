"""``robotkit sweep``: many runs from one command, on a local Ray or a cluster."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from robotkit.cli.params import RobotName
from robotkit.errors import first_line

if TYPE_CHECKING:
    from robotkit.train.sweep import SweepSpec


@click.command()
@click.option("--robot", "robots", multiple=True, type=RobotName(), help="Repeatable [pendulum].")
@click.option("--algo", "algos", multiple=True, help="Repeatable [r-td3].")
@click.option("--seeds", default=None, help="0-2 or 0,3,7 [0].")
@click.option("--steps", type=click.IntRange(min=1), default=None, help="Per trial [200000].")
@click.option(
    "--set",
    "axes",
    multiple=True,
    metavar="OPTION=V1,V2",
    help="Sweep a trainer option, e.g. --set grad-clip=0.1,none (repeatable: a product).",
)
@click.option(
    "--option",
    "options",
    multiple=True,
    metavar="OPTION=VALUE",
    help="A trainer option every trial gets, e.g. --option warmup-steps=1000.",
)
@click.option(
    "--config",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    default=None,
    help="A TOML file: robots, algos, seeds, steps, [options], [axes] (flags override).",
)
@click.option(
    "--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Sweep folder."
)
@click.option("--address", default=None, help="A Ray cluster to join [RAY_ADDRESS, else local].")
@click.option("--cpus", type=click.IntRange(min=1), default=None, help="Local Ray's CPUs [all].")
@click.option("--no-ray", is_flag=True, help="Run the trials one after another, without Ray.")
def sweep(
    robots: tuple[str, ...],
    algos: tuple[str, ...],
    seeds: str | None,
    steps: int | None,
    axes: tuple[str, ...],
    options: tuple[str, ...],
    config: Path | None,
    out: Path,
    address: str | None,
    cpus: int | None,
    no_ray: bool,
) -> None:
    """Train every combination of --robot, --algo, --seeds and each --set axis, one run
    directory per trial in --out, as Ray tasks of one CPU each; then print the report.

    Rerun the same command to resume: finished trials are skipped, interrupted ones resume
    from their checkpoints, failed ones are retried once and then reported.
    """
    from robotkit.cli.train import Interrupted
    from robotkit.train.report import markdown_table, report
    from robotkit.train.sweep import (
        SweepSpec,
        failed,
        parse_axis,
        parse_option,
        parse_seeds,
        run_sweep,
    )

    try:
        base = SweepSpec.from_toml(config) if config else None
        fixed = dict(parse_option(text) for text in options)
        spec = SweepSpec(
            robots=robots or (base.robots if base else ("pendulum",)),
            algos=algos or (base.algos if base else ("r-td3",)),
            seeds=parse_seeds(seeds) if seeds else (base.seeds if base else (0,)),
            steps=steps or (base.steps if base else 200_000),
            options={**(base.options if base else {}), **fixed},
            axes={**(base.axes if base else {}), **dict(parse_axis(text) for text in axes)},
        )
        _check_trials(spec, out)
        results = run_sweep(spec, out, address=address, cpus=cpus, use_ray=not no_ray,
                            progress=lambda line: click.echo(line, err=True))  # fmt: skip
        bad = failed(results)
        if len(bad) < len(results):
            click.echo(markdown_table(report([out])))
    except KeyboardInterrupt as interrupt:
        raise Interrupted(
            "interrupted; the running trial saved a checkpoint: rerun the same command to "
            "resume the sweep"
        ) from interrupt
    except (ValueError, OSError) as error:
        raise click.ClickException(first_line(error)) from error
    if bad:
        names = ", ".join(r.name for r in bad)
        raise click.ClickException(f"{len(bad)} trial(s) failed twice: {names}")


def _check_trials(spec: SweepSpec, out: Path) -> None:
    """Every trial's ``robotkit train`` command, checked as train checks it (``--dry-run``)
    before any trial starts: a misspelt algorithm, option or value is one line, and the
    sweep folder is not touched."""
    from robotkit.cli.train import train

    for trial in spec.trials():
        arguments = trial.command(out / trial.name, resume=False)[4:]  # after "robotkit train"
        try:
            train.main([*arguments, "--dry-run"], prog_name="robotkit train", standalone_mode=False)
        except click.ClickException as error:
            raise click.ClickException(
                f"trial {trial.name}: {error.format_message()}; no trial was started"
            ) from error
