"""``robotkit encoder-memory``: how far back a frozen GRU remembers, a thin shell over
``robotkit.train.memory``."""

from __future__ import annotations

from pathlib import Path

import click

from robotkit.cli.params import need_torch
from robotkit.errors import first_line
from robotkit.robots import robot_names


@click.command("encoder-memory")
@click.argument("run_dir", required=False, type=click.Path(file_okay=False, path_type=Path))
@click.option("--robot", type=click.Choice(robot_names()), default="pendulum", show_default=True)
@click.option("--hidden", type=click.IntRange(min=1), default=128, show_default=True)
@click.option("--layers", type=click.IntRange(min=1), default=3, show_default=True)
@click.option("--recurrent-scale", type=float, default=1.0, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--episode-steps", type=click.IntRange(min=10), default=500, show_default=True)
@click.option("--max-lag", type=click.IntRange(min=1), default=100, show_default=True)
@click.option("--threshold", type=float, default=0.01, show_default=True)
@click.option("--device", default="twin", show_default=True)
def encoder_memory(
    run_dir: Path | None,
    robot: str,
    hidden: int,
    layers: int,
    recurrent_scale: float,
    seed: int,
    episode_steps: int,
    max_lag: int,
    threshold: float,
    device: str,
) -> None:
    """How many steps back a frozen GRU's encoding still reflects an observation.

    Uses RUN_DIR's encoder, or a fresh one from the options. Records a random-action
    trajectory on ROBOT, perturbs one observation and measures the encoding's change k
    steps later, relative to its peak.
    """
    need_torch()
    from robotkit.train.memory import memory_of

    try:
        report, description = memory_of(
            run_dir,
            robot,
            hidden,
            layers,
            recurrent_scale,
            seed,
            episode_steps,
            max_lag,
            threshold,
            device,
        )
    except (ValueError, OSError) as error:
        raise click.ClickException(first_line(error)) from error
    click.echo(description)
    click.echo(report.table(every=max(1, max_lag // 20)))
    click.echo(report.describe())
