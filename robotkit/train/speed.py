"""Process-wide settings that make small-network training fast on CPU.

PyTorch's CPU tensors come from ``malloc``. A 256x256 float32 activation (256 KiB) is above
glibc's initial mmap threshold, and when freed memory at the heap's top exceeds the trim
threshold glibc hands it back to the kernel: every update then page-faults its activations
and gradients in afresh. Raising both thresholds keeps that memory in the heap, and measured
on the pendulum it raises TD3's env steps/s by about 1.7x (``bench/throughput.py``).
Allocations above the mmap threshold (the replay arrays) are still mapped lazily.

Adam's second-moment estimates of parameters whose gradients are tiny (early in training,
or a dead unit) decay into float32's subnormal range (below 1.2e-38), and x86 cores compute
on subnormals through a microcode assist that is tens of times slower than the normal path:
measured on the pendulum, torch's fused Adam step took 0.74 ms instead of 0.10 ms, and
back-to-back TD3 runs trained at 148-193 env steps/s against 117-170 without flushing.
:func:`flush_denormals` turns on flush-to-zero for the training thread (as TensorFlow does
by default on CPU); values that small are zero to every quantity training computes.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import torch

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


def flush_denormals() -> bool:
    """Flush subnormal floats to zero on the calling thread (threads it starts later
    inherit it); False where the CPU cannot (then nothing changes)."""
    return bool(torch.set_flush_denormal(True))
