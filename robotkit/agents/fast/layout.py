"""The stacked twin critic's layout beside ``nn.Linear``'s: what carries the fast path's
weights into two plain critics (the autograd TD3 starts from the fast path's draws, and the
tests compare the two)."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def stacked_to_linear(weight: Tensor, bias: Tensor, copy_index: int) -> tuple[Tensor, Tensor]:
    """One copy of a :class:`~robotkit.agents.fast.gradients.TwinQCritic` layer ([copies, in,
    out], [copies, 1, out]) in ``nn.Linear``'s layout ([out, in], [out])."""
    # clone, not contiguous(): a [in, 1] slice transposed is already contiguous, and
    # contiguous() would hand back a view of the stacked tensor
    return weight[copy_index].T.clone(), bias[copy_index, 0].clone()


def load_stacked_critic(
    critic: nn.Sequential, stacked: list[tuple[Tensor, Tensor]], index: int
) -> None:
    """Copy copy ``index`` of a stacked critic's layers into ``critic``'s ``nn.Linear``s."""
    linears = [layer for layer in critic if isinstance(layer, nn.Linear)]
    with torch.no_grad():
        for linear, (weight, bias) in zip(linears, stacked, strict=True):
            new_weight, new_bias = stacked_to_linear(weight, bias, index)
            linear.weight.copy_(new_weight)
            linear.bias.copy_(new_bias)
