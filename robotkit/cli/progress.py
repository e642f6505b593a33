"""The training progress display: a tqdm bar on a terminal, plain lines in a log file."""

from __future__ import annotations

import contextlib
import logging
import math
import shutil
import sys
import time
from collections.abc import Iterator
from typing import IO, TYPE_CHECKING, Any

import click

if TYPE_CHECKING:
    from robotkit.train.loop import Progress

LOG_LINE_INTERVAL_S = 30.0
"""When the output is not a terminal (a log file, nohup), one plain line this often."""


def fmt_return(value: float) -> str:
    return "—" if math.isnan(value) else f"{value:.1f}"


def describe(progress: Progress) -> str:
    """The figures beside the bar: current steps/s, the last return, the last evaluation,
    and the device faults ridden through, once there are any."""
    figures = (
        f"{progress.steps_per_s:.0f} steps/s  last return {fmt_return(progress.last_return)}  "
        f"last eval {fmt_return(progress.last_eval)}"
    )
    if progress.faults:
        plural = "" if progress.faults == 1 else "s"
        figures += f"  {progress.faults} fault{plural} ridden through ({progress.downtime_s:.0f} s)"
    return figures


class ProgressDisplay:
    """Shows :class:`~robotkit.train.loop.Progress` reports on ``stream`` (stderr).

    On a terminal: a bar with steps, %, elapsed time and ETA, redrawn in place (tqdm; the
    ``train`` extra brings it). Otherwise one plain line per ``LOG_LINE_INTERVAL_S``, and
    one at the end, so a log file gets readable lines instead of ``\\r`` updates."""

    def __init__(self, stream: IO[str] | None = None, terminal: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.terminal = self.stream.isatty() if terminal is None else terminal
        self._bar: Any = None
        self._last_line = -math.inf

    def __call__(self, progress: Progress) -> None:
        if self.terminal:
            self._draw(progress)
            return
        now = time.monotonic()
        if now - self._last_line >= LOG_LINE_INTERVAL_S or progress.step == progress.total:
            self._last_line = now
            percent = 100.0 * progress.step / max(progress.total, 1)
            click.echo(
                f"step {progress.step:,}/{progress.total:,} ({percent:.0f}%)  {describe(progress)}",
                file=self.stream,
            )

    def _draw(self, progress: Progress) -> None:
        if self._bar is None:
            from tqdm import tqdm

            # a terminal that reports no size (some CI consoles) draws nothing in tqdm
            size = shutil.get_terminal_size((100, 24))
            self._bar = tqdm(
                total=progress.total,
                initial=progress.step,
                unit="step",
                file=self.stream,
                ncols=size.columns,
                nrows=size.lines,
                smoothing=0.1,
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]",
            )
        self._bar.set_postfix_str(describe(progress), refresh=False)
        self._bar.update(progress.step - self._bar.n)

    def note(self, line: str) -> None:
        """A message between the progress lines (above the bar, which stays drawn)."""
        if self._bar is not None:
            self._bar.write(line, file=self.stream)
        else:
            click.echo(line, file=self.stream)

    def close(self) -> None:
        """End the bar (before any other output)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class NoteHandler(logging.Handler):
    """Shows the library's log records (``robotkit.*``, INFO and up) as notes of a
    :class:`ProgressDisplay`, e.g. what ``--compile`` auto measured and chose."""

    def __init__(self, display: ProgressDisplay) -> None:
        super().__init__(logging.INFO)
        self.display = display

    def emit(self, record: logging.LogRecord) -> None:
        prefix = "" if record.levelno < logging.WARNING else "warning: "
        self.display.note(prefix + record.getMessage())


@contextlib.contextmanager
def library_notes(display: ProgressDisplay) -> Iterator[None]:
    """While inside: robotkit's INFO and WARNING log records show on ``display``."""
    library = logging.getLogger("robotkit")
    handler = NoteHandler(display)
    level = library.level
    library.addHandler(handler)
    library.setLevel(logging.INFO)
    try:
        yield
    finally:
        library.removeHandler(handler)
        library.setLevel(level)
