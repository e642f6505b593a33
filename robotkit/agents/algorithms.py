"""The algorithms robotkit trains, as a plain table: which update rule, which feature
encoder, which actions. It imports nothing (no torch, no agent): every layer may read it;
``robotkit.agents.registry`` builds the agents."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AlgoInfo:
    """One trainable algorithm: an update rule behind a feature encoder."""

    name: str
    """Name on the command line (``r-td3``)."""
    family: str
    """Update rule: ``td3``, ``ddpg``, ``sac`` or ``dqn``."""
    encoder: str
    """Feature encoder: ``none``, ``gru`` (R-), ``gru-action`` (RA-) or ``stack``."""
    discrete: bool
    """True for discrete-action algorithms (they need a robot's discrete env)."""
    summary: str
    """One line for ``--help``."""


ALGORITHMS: dict[str, AlgoInfo] = {
    info.name: info
    for info in (
        AlgoInfo("td3", "td3", "none", False, "TD3 (Fujimoto et al. 2018)"),
        AlgoInfo("r-td3", "td3", "gru", False, "TD3 on observation + frozen GRU encoding"),
        AlgoInfo(
            "ra-td3", "td3", "gru-action", False, "TD3 on a GRU of (previous action, observation)"
        ),
        AlgoInfo("stack-td3", "td3", "stack", False, "TD3 on the last k observations"),
        AlgoInfo("sac", "sac", "none", False, "SAC with automatic entropy tuning"),
        AlgoInfo("ddpg", "ddpg", "none", False, "DDPG (Fujimoto's 'OurDDPG' variant)"),
        AlgoInfo("dqn", "dqn", "none", True, "Double DQN on the discrete action table"),
        AlgoInfo("r-dqn", "dqn", "gru", True, "Double DQN on observation + frozen GRU encoding"),
    )
}


def get_algo(name: str) -> AlgoInfo:
    """The algorithm called ``name``; a one-line ValueError listing the known ones."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


AGENT_CLASSES = {
    "td3": "robotkit.agents.td3:ReferenceTD3Agent",
    "ddpg": "robotkit.agents.ddpg:DDPG",
    "sac": "robotkit.agents.sac:SAC",
    "dqn": "robotkit.agents.dqn:DQN",
}
"""Update rule of each family in plain autograd, as ``module:class`` (imported on use: they
need torch)."""

FAST_AGENT_CLASSES = {
    "td3": "robotkit.agents.fast.td3:TD3",
}
"""The families with a fast path (``--fast-path on``, the default): the same update with
hand-written, fused kernels, checked against the plain one."""
