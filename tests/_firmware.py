"""Building the firmware's host programs from tests: one build folder, one lock."""

from __future__ import annotations

import fcntl
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
BUILD = FIRMWARE / "build"


@contextmanager
def build_lock() -> Iterator[None]:
    """Serialise builds, so two pytest processes never race in one build folder."""
    BUILD.mkdir(parents=True, exist_ok=True)
    with (BUILD / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def make(target: str, *variables: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``make TARGET`` in firmware/ (cached under firmware/build)."""
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    with build_lock():
        return subprocess.run(
            ["make", "-j1", "-C", str(FIRMWARE), target, f"BUILD={BUILD}", *variables],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )


def build_host_program(target: str, binary: str) -> Path:
    """Build one of the firmware's host programs (``console-host``, ``board-host``)."""
    result = make(target)
    assert result.returncode == 0, (result.stdout + result.stderr)[-3000:]
    return BUILD / "native" / binary


def need(tool: str) -> None:
    if shutil.which(tool) is None:
        pytest.skip(f"{tool} is not installed")
