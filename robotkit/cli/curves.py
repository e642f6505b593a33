"""``robotkit plot`` and ``robotkit report``: learning curves and the paper's table over
run directories, thin shells over ``robotkit.train.plot`` and ``robotkit.train.report``."""

from __future__ import annotations

from pathlib import Path

import click

from robotkit.cli.params import need_torch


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
        raise click.ClickException(str(error).splitlines()[0]) from error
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
def report(paths: tuple[Path, ...], output: Path | None, curves: Path | None) -> None:
    """A table in the paper's form over the run directories in PATHS (runs, or folders of
    runs such as a sweep's): per algorithm and task, final and best evaluation (mean ± std
    over seeds), the top-5 seeds' best, steps until solved, mean abs(Δaction), safety trips."""
    need_torch()
    from robotkit.train.report import markdown_table, plot_curves, read_curves, rows_of
    from robotkit.train.report import stopped_short as short_of

    try:
        runs = read_curves(paths)
        rows = rows_of(runs)
        table = markdown_table(rows)
        if output is not None:
            from robotkit.atomic import atomic_write_text

            atomic_write_text(output, table + "\n")
        written = plot_curves(rows, curves) if curves is not None else []
    except (ValueError, OSError) as error:
        raise click.ClickException(str(error).splitlines()[0]) from error
    click.echo(table)
    short = short_of(runs)
    if short:
        names = ", ".join(curve.describe_progress() for curve in short)
        click.echo(f"warning: left out {len(short)} run(s) short of their steps: {names}", err=True)
    for path in [*([output] if output else []), *written]:
        click.echo(f"wrote {path}", err=True)
