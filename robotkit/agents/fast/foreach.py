"""Polyak averaging and hard copies of many tensors in one fused call each (torch's
``_foreach`` kernels, private API: kept here, behind two plain functions every agent uses)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor


def polyak_update(params: Sequence[Tensor], target_params: Sequence[Tensor], tau: float) -> None:
    """target ← (1 - τ)·target + τ·online, for every pair, in one fused call."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target_params), list(params), tau)


def hard_update(params: Sequence[Tensor], target_params: Sequence[Tensor]) -> None:
    """target ← online."""
    with torch.no_grad():
        torch._foreach_copy_(list(target_params), list(params))
