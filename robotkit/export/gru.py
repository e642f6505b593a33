"""One step of a multi-layer ``nn.GRU`` written as plain matrix products, for export.

ONNX has a ``GRU`` operator, but for one step of a small GRU onnxruntime spends most of
its time around it (per-layer slicing, transposes, the operator's sequence machinery).
Written out, a step is a few MatMuls and elementwise ops that onnxruntime runs faster and
that every ONNX runtime supports. :class:`GRUStep` computes exactly what ``nn.GRU`` does:

    r = σ(W_ir x + b_ir + W_hr h + b_hr)
    z = σ(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))
    h' = (1 - z) ⊙ n + z ⊙ h = n + z ⊙ (h - n)

Per layer the input and recurrent products share one MatMul on ``[x, h]``: the columns of
its weight are ``[r | z | n from x | n from h]`` (the ``n`` blocks hold zeros for the other
half, because ``r`` multiplies only the recurrent part of ``n``).
"""

from __future__ import annotations

import torch
from torch import nn


class GRUStep(nn.Module):
    """Drop-in for an ``nn.GRU`` called on a sequence of length one.

    Called as the GRU is, ``(input, hx) -> (output, h_n)`` with ``input`` of shape
    ``[1, B, in]`` (``[B, 1, in]`` when ``batch_first``) and ``hx`` of shape ``[L, B, H]``.
    """

    def __init__(self, gru: nn.GRU) -> None:
        super().__init__()
        if gru.bidirectional or gru.proj_size:
            raise ValueError("only unidirectional GRUs without projections can be exported")
        self.batch_first = gru.batch_first
        self.num_layers = gru.num_layers
        self.hidden_size = hidden = gru.hidden_size
        for layer in range(gru.num_layers):
            w_ih = getattr(gru, f"weight_ih_l{layer}").detach()
            w_hh = getattr(gru, f"weight_hh_l{layer}").detach()
            inputs = w_ih.shape[1]
            weight = torch.zeros(inputs + hidden, 4 * hidden, dtype=w_ih.dtype)
            # torch stores gate rows in the order r, z, n
            weight[:inputs, : 3 * hidden] = w_ih.T
            weight[inputs:, : 2 * hidden] = w_hh[: 2 * hidden].T
            weight[inputs:, 3 * hidden :] = w_hh[2 * hidden :].T
            self.register_buffer(f"weight_l{layer}", weight)
            if gru.bias:
                b_ih = getattr(gru, f"bias_ih_l{layer}").detach()
                b_hh = getattr(gru, f"bias_hh_l{layer}").detach()
                bias = torch.cat(
                    [
                        b_ih[: 2 * hidden] + b_hh[: 2 * hidden],
                        b_ih[2 * hidden :],
                        b_hh[2 * hidden :],
                    ]
                )
                self.register_buffer(f"bias_l{layer}", bias)
        self.has_bias = gru.bias

    def forward(
        self, input: torch.Tensor, hx: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x = input[:, 0] if self.batch_first else input[0]
        if hx is None:
            hx = x.new_zeros(self.num_layers, x.shape[0], self.hidden_size)
        hidden = self.hidden_size
        states = []
        for layer in range(self.num_layers):
            h = hx[layer]
            gates = torch.cat([x, h], dim=-1) @ getattr(self, f"weight_l{layer}")
            if self.has_bias:
                gates = gates + getattr(self, f"bias_l{layer}")
            rz = torch.sigmoid(gates[:, : 2 * hidden])
            r, z = rz[:, :hidden], rz[:, hidden:]
            n = torch.tanh(gates[:, 2 * hidden : 3 * hidden] + r * gates[:, 3 * hidden :])
            x = n + z * (h - n)
            states.append(x)
        output = x.unsqueeze(1) if self.batch_first else x.unsqueeze(0)
        return output, torch.stack(states)
