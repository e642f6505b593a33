"""The registry: the table of algorithms (``robotkit.agents.algorithms``) and the factory
that builds an algorithm's update rule around a policy."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from robotkit.agents.algorithms import AGENT_CLASSES, ALGORITHMS, AlgoInfo, get_algo

if TYPE_CHECKING:  # the registry imports without torch; the agents come in on use
    import numpy as np

    from robotkit.agents.base import Agent
    from robotkit.agents.policy import TorchPolicy
    from robotkit.agents.settings import AgentSettings

__all__ = ["AGENT_CLASSES", "ALGORITHMS", "AlgoInfo", "agent_class", "get_algo", "make_agent"]


def agent_class(family: str) -> Any:
    """The update rule class of ``family``."""
    module, name = AGENT_CLASSES[family].split(":")
    return getattr(importlib.import_module(module), name)


def make_agent(config: AgentSettings, policy: TorchPolicy, rng: np.random.Generator) -> Agent:
    """The update rule of ``config.algo`` around ``policy``'s actor (the TD3 family's
    autograd reference where ``config.fast_path`` is off)."""
    family = get_algo(config.algo).family
    if family == "td3" and not config.fast_path:
        from robotkit.agents.reference import ReferenceTD3Agent

        return ReferenceTD3Agent(config, policy, rng)
    agent: Agent = agent_class(family)(config, policy, rng)
    return agent
