"""Process-wide speed settings of training: subnormal flushing (run in fresh interpreters,
since the setting is thread state that would leak into the other tests)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")

PROBE = """
import sys, threading, torch
from pathlib import Path
from robotkit.train.config import TrainConfig
from robotkit.train.loop import Trainer

def survives() -> bool:  # a subnormal times one stays subnormal unless flushed
    return bool((torch.tensor([1e-39]) * 1.0).item() != 0.0)

before = survives()
config = TrainConfig(algo="td3", steps=10, hidden=(8,), flush_denormals=sys.argv[1] == "on")
Trainer(config, Path(sys.argv[2]))
seen = []
thread = threading.Thread(target=lambda: seen.append(survives()))
thread.start()
thread.join()
print(before, survives(), seen[0])
"""


def probe(tmp_path: Path, setting: str) -> list[str]:
    command = [sys.executable, "-c", PROBE, setting, str(tmp_path / f"run-{setting}")]
    output = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    return output.split()


def test_trainer_flushes_subnormals_on_its_thread_and_the_threads_it_starts(
    tmp_path: Path,
) -> None:
    assert probe(tmp_path, "on") == ["True", "False", "False"]


def test_flushing_can_be_turned_off(tmp_path: Path) -> None:
    assert probe(tmp_path, "off") == ["True", "True", "True"]
