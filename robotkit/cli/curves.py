"""``robotkit plot`` and ``robotkit report``: learning curves and the paper's table over
run directories, thin shells over ``robotkit.train.plot`` and ``robotkit.train.report``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import click

from robotkit.cli.params import need_torch
from robotkit.errors import first_line

if TYPE_CHECKING:  # the trainer's modules load only when a command runs
    from robotkit.cli.scores import DeviceScore
    from robotkit.train.report import ReportRow


@click.command()
@click.argument(
    "run_dirs", nargs=-1, required=True, type=click.Path(file_okay=False, path_type=Path)
)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=Path("curves.png"),
    show_default=True,
)
@click.option("--title", default=None)
def plot(run_dirs: tuple[Path, ...], output: Path, title: str | None) -> None:
    """Draw the learning curves of one or more RUN_DIRS into one PNG."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as error:
        raise click.ClickException(
            "plotting needs matplotlib: pip install 'robotkit[train]'"
        ) from error
    from robotkit.train.plot import plot_runs

    try:
        path = plot_runs(run_dirs, output, title)
    except (ValueError, OSError) as error:
        raise click.ClickException(first_line(error)) from error
    click.echo(f"wrote {path}")


@click.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the table (Markdown) here.",
)
@click.option(
    "--curves",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write one learning-curve PNG per task into this folder (needs matplotlib).",
)
@click.option(
    "--device",
    "devices",
    multiple=True,
    help="Also score each run's policy on this device (twin, twin://hardware, a realism "
    "TOML, ...); several give the transfer matrix: a column per device, mean ± std over seeds.",
)
@click.option(
    "--episodes",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Episodes per run and --device.",
)
@click.option(
    "--checkpoint",
    default="best",
    show_default=True,
    help="The policy --device scores: 'best', 'latest' or a step_... folder.",
)
def report(
    paths: tuple[Path, ...],
    output: Path | None,
    curves: Path | None,
    devices: tuple[str, ...],
    episodes: int,
    checkpoint: str,
) -> None:
    """A table in the paper's form over the run directories in PATHS (runs, or folders of
    runs such as a sweep's): per algorithm and task, final and best evaluation (mean ± std
    over seeds), the top-5 seeds' best, steps until solved, mean abs(Δaction), safety trips.
    With --device, each run's policy is also scored on each device (its first reset seeded
    as the run's evaluations are), a column per device."""
    need_torch()
    from robotkit.train.report import markdown_table, plot_curves, read_curves, rows_of
    from robotkit.train.report import stopped_short as short_of

    try:
        runs = read_curves(paths)
        rows = rows_of(runs)
        table = markdown_table(rows)
        click.echo(table)  # before the scoring on --device, which takes a while
        if devices:
            matrix = transfer_matrix(rows, devices, episodes, checkpoint)
            click.echo("\n" + matrix)
            table += "\n\n" + matrix
        if output is not None:
            from robotkit.atomic import atomic_write_text

            atomic_write_text(output, table + "\n")
        written = plot_curves(rows, curves) if curves is not None else []
    except (ValueError, OSError) as error:
        raise click.ClickException(first_line(error)) from error
    short = short_of(runs)
    if short:
        names = ", ".join(curve.describe_progress() for curve in short)
        click.echo(f"warning: left out {len(short)} run(s) short of their steps: {names}", err=True)
    for path in [*([output] if output else []), *written]:
        click.echo(f"wrote {path}", err=True)


def transfer_matrix(
    rows: Sequence[ReportRow], devices: tuple[str, ...], episodes: int, checkpoint: str
) -> str:
    """Every run of ``rows`` scored on every device (each line said on stderr as it comes,
    the work is long): the transfer table."""
    from robotkit.cli.evaluate import score_on_device
    from robotkit.cli.scores import TransferRow, seeds_cell, transfer_table
    from robotkit.devices import DeviceError
    from robotkit.train.episodes import EVAL_SEED_OFFSET
    from robotkit.train.rundir import RunDir

    transfer = []
    for row in rows:
        scores: dict[str, list[DeviceScore]] = {device: [] for device in devices}
        for curve in row.runs:
            try:
                run = RunDir.open(curve.path)
                policy = run.load_policy(checkpoint)
            except (ValueError, OSError) as error:
                _cannot_score(curve.path, "any device", error)
                continue
            first_seed = run.config.seed + EVAL_SEED_OFFSET
            for device in devices:
                try:
                    score = score_on_device(run.config, policy, device, episodes, first_seed)
                except (ValueError, OSError, DeviceError) as error:  # a cell, not the table
                    _cannot_score(curve.path, device, error)
                    continue
                scores[device].append(score)
                click.echo(f"{curve.path} on {device}: {seeds_cell([score])}", err=True)
        transfer.append(TransferRow(row.task, row.label, scores, seeds=row.seeds))
    heading = (
        f"Each run's `{checkpoint}` policy, {episodes} episodes per device (the first reset "
        "seeded as the run's evaluations), mean ± std over seeds:"
    )
    return "\n".join([heading, "", *transfer_table(transfer, devices)])


def _cannot_score(run_path: Path, device: str, error: BaseException) -> None:
    reason = first_line(error)
    click.echo(f"warning: {run_path} on {device} left out: {reason}", err=True)
