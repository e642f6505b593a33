"""The autograd TD3 the fast path is checked against now is :mod:`robotkit.agents.td3`;
the stacked critic's layout conversion is :mod:`robotkit.agents.fast.layout`. These names
stay importable from here."""

from __future__ import annotations

from robotkit.agents.fast.layout import load_stacked_critic, stacked_to_linear
from robotkit.agents.td3 import ReferenceTD3, ReferenceTD3Agent, TD3Settings

__all__ = [
    "ReferenceTD3",
    "ReferenceTD3Agent",
    "TD3Settings",
    "load_stacked_critic",
    "stacked_to_linear",
]
