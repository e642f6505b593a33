"""A fast-path TD3's whole state carried into an autograd TD3, for the tests that compare
the two (weights from the stacked layout, both Adams' moments and step counts)."""

from __future__ import annotations

import copy

from torch import Tensor, nn

from robotkit.agents.fast.layout import load_stacked_critic
from robotkit.agents.fast.td3 import TD3
from robotkit.agents.td3 import ReferenceTD3, TD3Settings, critics_from_stacked


def from_td3(agent: TD3) -> ReferenceTD3:
    """A reference holding a copy of ``agent``'s whole state: networks, targets and both
    Adams' moments and step counts (its update count too, for the policy delay)."""
    config = agent.config
    settings = TD3Settings.of(config, adam_eps=agent.steps.critic_adam.eps)
    critics = critics_from_stacked(agent.critic.layers, agent.policy, config.hidden)
    actor = copy.deepcopy(agent.actor)
    reference = ReferenceTD3(actor, critics, settings)
    for index, critic in enumerate((reference.target_critic1, reference.target_critic2)):
        load_stacked_critic(critic, agent.target_critic.layers, index)
    reference.target_actor.load_state_dict(agent.target_actor.state_dict())
    _copy_adam_state(agent, reference)
    reference.updates = agent.updates
    return reference


def _copy_adam_state(agent: TD3, reference: ReferenceTD3) -> None:
    actor_state = agent.actor_optimizer.state
    for mine, theirs in zip(reference.actor.parameters(), agent.actor.parameters(), strict=True):
        if theirs in actor_state:
            reference.actor_optimizer.state[mine] = copy.deepcopy(actor_state[theirs])
    critic_state = agent.critic_optimizer.state
    for index, critic in enumerate((reference.critic1, reference.critic2)):
        linears = [layer for layer in critic if isinstance(layer, nn.Linear)]
        for linear, (weight, bias) in zip(linears, agent.critic.layers, strict=True):
            if weight not in critic_state:
                continue
            pairs: tuple[tuple[Tensor, Tensor, bool], ...] = (
                (linear.weight, weight, True),
                (linear.bias, bias, False),
            )
            for own, stacked, is_weight in pairs:
                state = critic_state[stacked]
                moments = {}
                for key in ("exp_avg", "exp_avg_sq"):
                    if is_weight:
                        moments[key] = state[key][index].T.clone()
                    else:
                        moments[key] = state[key][index, 0].clone()
                reference.critic_optimizer.state[own] = {"step": state["step"].clone(), **moments}
