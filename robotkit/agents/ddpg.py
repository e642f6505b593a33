"""DDPG as Fujimoto's ``OurDDPG.py``: one critic, no smoothing, actor and targets every step."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the PyTorch convention
from torch import Tensor

from robotkit.agents.base import (
    Agent,
    adam,
    exploration_for,
    frozen_copy,
    noisy_action,
    polyak_update,
)
from robotkit.agents.batch import Batch
from robotkit.agents.exploration import NoiseProcess
from robotkit.agents.fast.gradients import linear_layers
from robotkit.agents.fast.numpy_actor import NumpyActor
from robotkit.agents.networks import QCritic, first_linear, init_first_layer
from robotkit.agents.policy import TorchPolicy
from robotkit.agents.settings import AgentSettings


class DDPG(Agent):
    """Deep deterministic policy gradient (Lillicrap et al. 2016)."""

    loss_names = ("critic_loss", "actor_loss")

    def __init__(self, config: AgentSettings, policy: TorchPolicy, rng: np.random.Generator):
        super().__init__(config, policy, rng)
        self.exploration: NoiseProcess = exploration_for(config, policy.action_dim, rng)
        assert config.learning_rate is not None
        self.actor = policy.actor
        self.critic = QCritic(policy.encoder.feature_dim, policy.action_dim, config.hidden)
        init_first_layer(first_linear(self.critic).weight, config.feature_init, policy.encoder)
        self.target_actor = frozen_copy(self.actor)
        self.target_critic = frozen_copy(self.critic)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self.online = [*self.actor_params, *self.critic_params]
        self.targets = [*self.target_actor.parameters(), *self.target_critic.parameters()]
        self.actor_optimizer = adam(self.actor_params, config.learning_rate)
        self.critic_optimizer = adam(self.critic_params, config.learning_rate)
        self.parts = {
            "actor": self.actor,
            "critic": self.critic,
            "target_actor": self.target_actor,
            "target_critic": self.target_critic,
            "actor_optimizer": self.actor_optimizer,
            "critic_optimizer": self.critic_optimizer,
        }
        self._acting = NumpyActor(linear_layers(self.actor))  # views: Adam updates in place

    def explore(self, feature: Tensor, step: int) -> np.ndarray:
        """π(feature) plus N(0, σ²), clipped to [-1, 1]; π in numpy (:class:`NumpyActor`)."""
        return noisy_action(self._acting, feature, self.exploration)

    def update(self, batch: Batch, step: int) -> None:
        c = self.config
        with torch.no_grad():
            next_q = self.target_critic(batch.next_features, self.target_actor(batch.next_features))
            next_q = batch.rewards + (1.0 - batch.dones) * c.gamma * next_q

        critic_loss = F.mse_loss(self.critic(batch.features, batch.actions), next_q)
        self._gradient_step(self.critic_optimizer, critic_loss, self.critic_params)

        self.critic.requires_grad_(False)  # backpropagate through the critic, not into it
        actor_loss = -self.critic(batch.features, self.actor(batch.features)).mean()
        self._gradient_step(self.actor_optimizer, actor_loss, self.actor_params)
        self.critic.requires_grad_(True)

        polyak_update(self.online, self.targets, c.tau)
        self.updates += 1
        self._log(0, critic_loss)
        self._log(1, actor_loss)
