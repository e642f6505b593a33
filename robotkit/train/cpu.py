"""What this CPU can do, for the choices that depend on it (``--matmul-precision auto``).

bfloat16 products pay off only where the CPU multiplies bfloat16 natively: Intel's AMX
(``amx_bf16``) or AVX512-BF16 (``avx512_bf16``). Elsewhere oneDNN emulates them: on a 2-core
AMD EPYC without AVX-512 (December 2026) one float32 TD3 update took 8.2 ms and a bfloat16
one 182 ms, and training ran at 6 steps/s instead of 104-116. (A start-up probe of one
256² product was tried and rejected: on that machine it measured bfloat16 either 2x or 100x
slower than float32 from one call to the next, so the flags decide, not a timing.)
"""

from __future__ import annotations

import os
import platform
import shutil
import sysconfig
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

NATIVE_BFLOAT16_FLAGS = ("amx_bf16", "avx512_bf16")
"""``/proc/cpuinfo`` flags of CPUs that multiply bfloat16 in hardware."""


@dataclass(frozen=True)
class CpuInfo:
    """The CPU's model name and feature flags (empty where the OS does not tell)."""

    model: str
    flags: frozenset[str]

    @property
    def native_bfloat16(self) -> bool:
        return native_bfloat16(self.flags)

    def summary(self) -> str:
        """One line: the model and the features that decide robotkit's defaults."""
        shown = [flag for flag in ("avx2", "avx512f", *NATIVE_BFLOAT16_FLAGS) if flag in self.flags]
        precision = "native" if self.native_bfloat16 else "emulated"
        return f"{self.model}; {' '.join(shown) or 'no AVX2/AVX-512'}; bfloat16 {precision}"


def native_bfloat16(flags: Iterable[str]) -> bool:
    """Whether a CPU with these feature flags multiplies bfloat16 natively."""
    present = set(flags)
    return any(flag in present for flag in NATIVE_BFLOAT16_FLAGS)


def parse_cpuinfo(text: str) -> CpuInfo:
    """The first processor's model name and flags from ``/proc/cpuinfo``'s text."""
    model, flags = "", frozenset[str]()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and not model:
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = frozenset(value.split())
    return CpuInfo(model or _platform_name(), flags)


def _platform_name() -> str:
    return platform.processor() or platform.machine()


def cpu_info(cpuinfo: Path = Path("/proc/cpuinfo")) -> CpuInfo:
    """This machine's CPU (Linux reads ``/proc/cpuinfo``; elsewhere no flags are known,
    so nothing is assumed native)."""
    try:
        return parse_cpuinfo(cpuinfo.read_text())
    except OSError:
        return CpuInfo(_platform_name(), frozenset())


def compiler_available() -> bool:
    """Whether ``torch.compile``'s CPU backend can build here: a C++ compiler (``$CXX``,
    g++, clang++ or c++) and the Python headers it compiles against. A ``$CXX`` that is set
    is the one inductor calls, so then only it counts."""
    chosen = os.environ.get("CXX", "")
    compilers = [chosen] if chosen else ["g++", "clang++", "c++"]
    has_compiler = any(shutil.which(name) for name in compilers)
    headers = Path(sysconfig.get_paths()["include"]) / "Python.h"
    return bool(has_compiler) and headers.is_file()
