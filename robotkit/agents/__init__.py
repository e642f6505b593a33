"""Agents: feature encoders, networks, the acting policy and one update rule per family.

The RL core: it imports nothing from ``robotkit.train`` (which owns run directories, the
loop and the CLI's configuration; a test holds that). Loading a policy from a run directory
is ``robotkit.train.load_policy``.

``robotkit.agents.algorithms`` (the table) and ``robotkit.agents.registry`` (the factory)
import without torch; everything else needs the ``train`` extra.
"""

from __future__ import annotations

from typing import Any

from robotkit.agents.algorithms import ALGORITHMS, AlgoInfo, get_algo

__all__ = ["ALGORITHMS", "AlgoInfo", "TorchPolicy", "build_policy", "get_algo"]


def __getattr__(name: str) -> Any:
    # torch is imported on first use only, so the registry stays light
    if name in ("TorchPolicy", "build_policy"):
        from robotkit.agents import policy

        return getattr(policy, name)
    raise AttributeError(name)
