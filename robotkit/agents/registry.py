"""The registry: the table of algorithms (``robotkit.agents.algorithms``) and the factory
that builds an algorithm's update rule around a policy."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from robotkit.agents.algorithms import (
    AGENT_CLASSES,
    ALGORITHMS,
    FAST_AGENT_CLASSES,
    AlgoInfo,
    get_algo,
)

if TYPE_CHECKING:  # the registry imports without torch; the agents come in on use
    import numpy as np

    from robotkit.agents.base import Agent
    from robotkit.agents.policy import TorchPolicy
    from robotkit.agents.settings import AgentSettings

__all__ = [
    "AGENT_CLASSES",
    "ALGORITHMS",
    "FAST_AGENT_CLASSES",
    "AlgoInfo",
    "agent_class",
    "get_algo",
    "make_agent",
]


def agent_class(family: str, fast_path: bool = True) -> Any:
    """The update rule class of ``family``: its fast path where it has one and
    ``fast_path`` is on, else the plain autograd one."""
    table = FAST_AGENT_CLASSES if fast_path and family in FAST_AGENT_CLASSES else AGENT_CLASSES
    module, name = table[family].split(":")
    return getattr(importlib.import_module(module), name)


def make_agent(config: AgentSettings, policy: TorchPolicy, rng: np.random.Generator) -> Agent:
    """The update rule of ``config.algo`` around ``policy``'s actor (``config.fast_path``
    chooses the TD3 family's fused kernels or its autograd update)."""
    family = get_algo(config.algo).family
    agent: Agent = agent_class(family, config.fast_path)(config, policy, rng)
    return agent
