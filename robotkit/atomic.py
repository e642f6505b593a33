"""Atomic file writes: the one way robotkit replaces a file that must never be half-written.

The content goes to a temporary file in the same folder (so the rename stays on one file
system), which is then renamed over the target: a reader sees the old file or the new one,
never a mix, and a crash leaves at most a ``.NAME.*`` temporary behind, never a truncated
target. A write that raises removes its temporary.

:func:`read_json` is the read side: a file that is missing, empty, cut short or not a JSON
object gives one ValueError naming it, instead of ``json``'s bare "Expecting value".
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Call ``write(temporary_path)``, then rename the temporary over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(handle)
    temporary = Path(name)
    try:
        write(temporary)
        temporary.chmod(0o666 & ~_umask())  # mkstemp makes it 0600; open() would 0666 - umask
        temporary.replace(path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def _umask() -> int:
    current = os.umask(0)
    os.umask(current)
    return current


def atomic_write_text(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` (UTF-8) atomically."""
    atomic_write(path, lambda temporary: temporary.write_text(text, "utf-8"))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` atomically."""
    atomic_write(path, lambda temporary: temporary.write_bytes(data))


def read_json(path: Path) -> dict[str, Any]:
    """The JSON object in ``path``; ValueError naming the file if it is missing, empty,
    cut short or not an object."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"{path} is missing") from None
    except UnicodeDecodeError as error:
        raise ValueError(f"{path} is damaged: not UTF-8 text ({error.reason})") from None
    if not text.strip():
        raise ValueError(f"{path} is empty")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        where = "cut short" if error.pos >= len(text.rstrip()) else "damaged or cut short"
        at = f"line {error.lineno} column {error.colno}"
        raise ValueError(f"{path} is {where}: not valid JSON ({error.msg}, {at})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} is damaged: holds {type(data).__name__}, not a JSON object")
    return data
