"""Agents: feature encoders, networks, the acting policy and one update rule per family.

Importing this package needs torch (the ``train`` extra).
"""

from __future__ import annotations

from robotkit.agents.policy import TorchPolicy, build_policy, load_policy
from robotkit.agents.registry import ALGORITHMS, AlgoInfo, get_algo

__all__ = ["ALGORITHMS", "AlgoInfo", "TorchPolicy", "build_policy", "get_algo", "load_policy"]
