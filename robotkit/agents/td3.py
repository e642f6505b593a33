"""TD3 (Fujimoto et al. 2018) in plain autograd: what an update does, top to bottom.

This module says it the way Fujimoto's ``TD3.py`` and CleanRL's ``td3_continuous_action.py``
say it: ``torch.nn`` layers, ``loss.backward()``, ``torch.nn.utils.clip_grad_norm_`` and
``torch.optim.Adam`` (``--fast-path off`` trains with it). The fast path
(:mod:`robotkit.agents.fast.td3`, the default) writes the same gradients by hand, keeps both
critics in one stacked network, steps its own Adam and may run products in bfloat16 or
compile the whole update; none of that is meant to change what an update does, and
``tests/test_reference.py`` runs both from the same state on the same batches and noise and
compares every parameter, Adam moment and loss.

The R-, RA- and stack- variants need no reference of their own: their encoders run before
the replay buffer, so their update is TD3's on a wider feature vector.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from robotkit.agents.base import Agent, exploration_for, noisy_action
from robotkit.agents.batch import Batch
from robotkit.agents.exploration import NoiseProcess
from robotkit.agents.fast.gradients import TwinQCritic
from robotkit.agents.fast.layout import load_stacked_critic
from robotkit.agents.networks import init_first_layer, mlp
from robotkit.agents.policy import TorchPolicy
from robotkit.agents.settings import AgentSettings


@dataclass(frozen=True)
class TD3Settings:
    """TD3's hyperparameters (the ``TrainConfig`` fields of the same names)."""

    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2
    grad_clip: float = 0.0
    """Max total gradient norm of each of actor and critics; 0: no clipping."""
    adam_eps: float = 1e-8
    """Adam's ε (torch's default)."""

    @classmethod
    def of(cls, config: AgentSettings, adam_eps: float = 1e-8) -> TD3Settings:
        """The settings a training configuration gives (resolved: its learning rate set)."""
        assert config.learning_rate is not None
        return cls(
            learning_rate=config.learning_rate,
            gamma=config.gamma,
            tau=config.tau,
            policy_noise=config.policy_noise,
            noise_clip=config.noise_clip,
            policy_delay=config.policy_delay,
            grad_clip=config.grad_clip or 0.0,
            adam_eps=adam_eps,
        )


class ReferenceTD3:
    """Actor, two critics, their targets and Adams, updated as in the TD3 paper."""

    def __init__(
        self,
        actor: nn.Module,
        critics: tuple[nn.Sequential, nn.Sequential],
        settings: TD3Settings,
    ) -> None:
        self.settings = settings
        self.actor = actor
        self.critic1, self.critic2 = critics
        self.target_actor = copy.deepcopy(actor).requires_grad_(False)
        self.target_critic1 = copy.deepcopy(self.critic1).requires_grad_(False)
        self.target_critic2 = copy.deepcopy(self.critic2).requires_grad_(False)
        self.actor_optimizer = torch.optim.Adam(
            actor.parameters(), lr=settings.learning_rate, eps=settings.adam_eps
        )
        self.critic_parameters = [*self.critic1.parameters(), *self.critic2.parameters()]
        self.critic_optimizer = torch.optim.Adam(
            self.critic_parameters, lr=settings.learning_rate, eps=settings.adam_eps
        )
        self.updates = 0

    @staticmethod
    def critic(feature_dim: int, action_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
        """One Q(s, a) network: an MLP on ``cat(feature, action)``."""
        return mlp(feature_dim + action_dim, hidden, 1)

    def update(
        self, features: Tensor, actions: Tensor, rewards: Tensor, next_features: Tensor,
        dones: Tensor, noise: Tensor,
    ) -> tuple[float, float | None]:  # fmt: skip
        """One TD3 iteration on a batch; ``noise`` ~ N(0, 1) shaped like ``actions`` is the
        target smoothing noise before scaling. Returns (critic loss, actor loss or None)."""
        s = self.settings
        with torch.no_grad():
            smoothing = (noise * s.policy_noise).clamp(-s.noise_clip, s.noise_clip)
            next_actions = (self.target_actor(next_features) + smoothing).clamp(-1.0, 1.0)
            next_inputs = torch.cat((next_features, next_actions), dim=1)
            target_q = torch.min(self.target_critic1(next_inputs), self.target_critic2(next_inputs))
            target = rewards + (1.0 - dones) * s.gamma * target_q

        inputs = torch.cat((features, actions), dim=1)
        critic_loss = nn.functional.mse_loss(self.critic1(inputs), target) + (
            nn.functional.mse_loss(self.critic2(inputs), target)
        )
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        if s.grad_clip:
            nn.utils.clip_grad_norm_(self.critic_parameters, s.grad_clip)
        self.critic_optimizer.step()

        actor_loss: float | None = None
        self.updates += 1
        if self.updates % s.policy_delay == 0:
            policy_inputs = torch.cat((features, self.actor(features)), dim=1)
            loss = -self.critic1(policy_inputs).mean()
            self.actor_optimizer.zero_grad()
            loss.backward()
            if s.grad_clip:
                nn.utils.clip_grad_norm_(list(self.actor.parameters()), s.grad_clip)
            self.actor_optimizer.step()
            actor_loss = float(loss.detach())
            self._polyak()
        return float(critic_loss.detach()), actor_loss

    def _polyak(self) -> None:
        tau = self.settings.tau
        pairs = (
            (self.actor, self.target_actor),
            (self.critic1, self.target_critic1),
            (self.critic2, self.target_critic2),
        )
        with torch.no_grad():
            for online, target in pairs:
                for param, target_param in zip(
                    online.parameters(), target.parameters(), strict=True
                ):
                    target_param.mul_(1.0 - tau).add_(param, alpha=tau)


def critics_from_stacked(
    stacked: list[tuple[Tensor, Tensor]], policy: TorchPolicy, hidden: tuple[int, ...]
) -> tuple[nn.Sequential, nn.Sequential]:
    """Two reference critics holding the two copies of a stacked critic's weights."""
    feature_dim, action_dim = policy.encoder.feature_dim, policy.action_dim
    critics = (
        ReferenceTD3.critic(feature_dim, action_dim, hidden),
        ReferenceTD3.critic(feature_dim, action_dim, hidden),
    )
    for index, critic in enumerate(critics):
        load_stacked_critic(critic, stacked, index)
    return critics


class ReferenceTD3Agent(Agent):
    """TD3 (and R-/RA-/stack-) trained by :class:`ReferenceTD3`: ``--fast-path off``.

    Slower, float32 and eager only, and its checkpoints hold two critic networks rather
    than the fast path's stacked pair, so a run keeps the path it started with. Its
    networks start from the same draws as the fast path's (the stacked critic is built and
    then split), so with the same seed both train from the same weights.
    """

    loss_names = ("critic_loss", "actor_loss")

    def __init__(self, config: AgentSettings, policy: TorchPolicy, rng: np.random.Generator):
        super().__init__(config, policy, rng)
        self.exploration: NoiseProcess = exploration_for(config, policy.action_dim, rng)
        # the critics start from the fast path's draws (its stacked pair, split), so with
        # one seed both paths train from the same weights
        stacked = TwinQCritic(policy.encoder.feature_dim, policy.action_dim, config.hidden)
        init_first_layer(stacked.weights[0], config.feature_init, policy.encoder)
        critics = critics_from_stacked(stacked.layers, policy, config.hidden)
        settings = TD3Settings.of(config)
        self.reference = ReferenceTD3(policy.actor, critics, settings)  # trains the policy's actor
        r = self.reference
        self.parts = {
            "actor": r.actor,
            "critic1": r.critic1,
            "critic2": r.critic2,
            "target_actor": r.target_actor,
            "target_critic1": r.target_critic1,
            "target_critic2": r.target_critic2,
            "actor_optimizer": r.actor_optimizer,
            "critic_optimizer": r.critic_optimizer,
        }

    def explore(self, feature: Tensor, step: int) -> np.ndarray:
        return noisy_action(self._act, feature, self.exploration)

    def _act(self, row: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            action: np.ndarray = self.reference.actor(torch.from_numpy(row)[None])[0].numpy()
        return action

    def update(self, batch: Batch, step: int) -> None:
        noise = torch.randn_like(batch.actions)
        critic_loss, actor_loss = self.reference.update(*batch, noise=noise)
        self._log(0, torch.tensor(critic_loss))
        if actor_loss is not None:
            self._log(1, torch.tensor(actor_loss))
        self.updates += 1

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "critic" in state and "critic1" not in state:
            raise ValueError(
                "this checkpoint is the fast path's (stacked critics); resume it without "
                "--fast-path off"
            )
        super().load_state_dict(state)
        self.reference.updates = self.updates
