"""Process-wide settings that make small-network training fast on CPU.

PyTorch's CPU tensors come from ``malloc``. A 256x256 float32 activation (256 KiB) is above
glibc's initial mmap threshold, and when freed memory at the heap's top exceeds the trim
threshold glibc hands it back to the kernel: every update then page-faults its activations
and gradients in afresh. Raising both thresholds keeps that memory in the heap, and measured
on the pendulum it raises TD3's env steps/s by about 1.7x (``bench/throughput.py``).
Allocations above the mmap threshold (the replay arrays) are still mapped lazily.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 1024 * 1024
"""Allocations up to 32 MiB come from the heap (glibc's own dynamic maximum on 64-bit)."""
TRIM_THRESHOLD = 256 * 1024 * 1024
"""Free heap memory kept before returning any to the kernel."""

_tuned = False


def tune_allocator() -> bool:
    """Set glibc's malloc thresholds (once per process); False where not glibc."""
    global _tuned
    if _tuned:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl or another libc
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    ok = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    ok = bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)) and ok
    _tuned = ok
    return ok
