"""TD3 (Fujimoto et al. 2018); with an R-/RA-/stack- encoder in front it is R-TD3 etc."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the PyTorch convention
from torch import Tensor

from robotkit.agents.base import Agent, adam, frozen_copy, gaussian_explore, polyak_update
from robotkit.agents.networks import QCritic
from robotkit.agents.policy import TorchPolicy
from robotkit.train.config import TrainConfig
from robotkit.train.replay import Batch


class TD3(Agent):
    """Twin critics, delayed actor and target updates, target policy smoothing."""

    loss_names = ("critic_loss", "actor_loss")

    def __init__(self, config: TrainConfig, policy: TorchPolicy, rng: np.random.Generator):
        super().__init__(config, policy, rng)
        feature_dim, action_dim = policy.encoder.feature_dim, policy.action_dim
        assert config.learning_rate is not None
        self.actor = policy.actor
        self.qf1 = QCritic(feature_dim, action_dim, config.hidden)
        self.qf2 = QCritic(feature_dim, action_dim, config.hidden)
        self.target_actor = frozen_copy(self.actor)
        self.target_qf1 = frozen_copy(self.qf1)
        self.target_qf2 = frozen_copy(self.qf2)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = [*self.qf1.parameters(), *self.qf2.parameters()]
        self.online = [*self.actor_params, *self.critic_params]
        self.targets = [
            *self.target_actor.parameters(),
            *self.target_qf1.parameters(),
            *self.target_qf2.parameters(),
        ]
        self.actor_optimizer = adam(self.actor_params, config.learning_rate)
        self.critic_optimizer = adam(self.critic_params, config.learning_rate)
        self.parts = {
            "actor": self.actor,
            "qf1": self.qf1,
            "qf2": self.qf2,
            "target_actor": self.target_actor,
            "target_qf1": self.target_qf1,
            "target_qf2": self.target_qf2,
            "actor_optimizer": self.actor_optimizer,
            "critic_optimizer": self.critic_optimizer,
        }

    def explore(self, feature: Tensor, step: int) -> np.ndarray:
        return gaussian_explore(self.policy, feature, self.config.exploration_noise, self.rng)

    def update(self, batch: Batch, step: int) -> None:
        c = self.config
        with torch.no_grad():
            noise = (torch.randn_like(batch.actions) * c.policy_noise).clamp(
                -c.noise_clip, c.noise_clip
            )
            next_actions = (self.target_actor(batch.next_features) + noise).clamp(-1.0, 1.0)
            qf1_next = self.target_qf1(batch.next_features, next_actions)
            qf2_next = self.target_qf2(batch.next_features, next_actions)
            next_q = batch.rewards + (1.0 - batch.dones) * c.gamma * torch.min(qf1_next, qf2_next)

        qf1_loss = F.mse_loss(self.qf1(batch.features, batch.actions), next_q)
        qf2_loss = F.mse_loss(self.qf2(batch.features, batch.actions), next_q)
        qf_loss = qf1_loss + qf2_loss
        self._gradient_step(self.critic_optimizer, qf_loss, self.critic_params)
        self._log(0, qf_loss)

        self.updates += 1
        if self.updates % c.policy_delay == 0:
            self.qf1.requires_grad_(False)  # backpropagate through qf1, not into it
            actor_loss = -self.qf1(batch.features, self.actor(batch.features)).mean()
            self._gradient_step(self.actor_optimizer, actor_loss, self.actor_params)
            self.qf1.requires_grad_(True)
            polyak_update(self.online, self.targets, c.tau)
            self._log(1, actor_loss)
