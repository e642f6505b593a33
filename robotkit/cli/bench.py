"""``robotkit bench NAME``: run one of the benchmarks in a source checkout's ``bench/``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import click

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def bench_names() -> list[str]:
    """Benchmarks found beside the package (``bench/*.py``), with dashes for underscores."""
    if not BENCH_DIR.is_dir():
        return []
    return sorted(path.stem.replace("_", "-") for path in BENCH_DIR.glob("*.py"))


# no --help of its own: ``robotkit bench NAME --help`` shows the benchmark's options
@click.command(
    context_settings={"ignore_unknown_options": True, "allow_extra_args": True},
    add_help_option=False,
)
@click.argument("name", required=False)
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
@click.pass_context
def bench(ctx: click.Context, name: str | None, args: tuple[str, ...]) -> None:
    """Run benchmark NAME (ARGS go to it; NAME --help shows its options); without NAME,
    list them.

    The benchmarks live in the source checkout's bench/ folder (not in the wheel) and print
    their figures beside the reference they are measured against.
    """
    if name in ("--help", "-h"):
        click.echo(ctx.get_help())
        return
    names = bench_names()
    if not names:
        raise click.ClickException(
            f"no benchmarks at {BENCH_DIR}: they ship with the source checkout, not the wheel"
        )
    if name is None:
        for known in names:
            click.echo(known)
        return
    if name not in names:
        raise click.ClickException(f"unknown benchmark {name!r}; known: {', '.join(names)}")
    script = BENCH_DIR / f"{name.replace('-', '_')}.py"
    completed = subprocess.run([sys.executable, str(script), *args], check=False)
    if completed.returncode:
        raise click.ClickException(f"{name} exited with status {completed.returncode}")
