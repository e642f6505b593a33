"""TD3 (Fujimoto et al. 2018); with an R-/RA-/stack- encoder in front it is R-TD3 etc."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from robotkit.agents.base import Agent, adam, frozen_copy, gaussian_explore, polyak_update
from robotkit.agents.mlp_grad import (
    TwinQCritic,
    actor_backward,
    actor_forward,
    allocate_gradients,
    linear_layers,
    q_input_gradient,
    twin_backward,
    twin_forward,
)
from robotkit.agents.policy import TorchPolicy
from robotkit.train.config import TrainConfig
from robotkit.train.replay import Batch


class TD3(Agent):
    """Twin critics, delayed actor and target updates, target policy smoothing.

    The gradients are written out by hand (:mod:`robotkit.agents.mlp_grad`) instead of
    taken by autograd, and both critics are one :class:`TwinQCritic`: fewer operations per
    update (p50 5.4 ms against 5.9 ms with autograd on the benchmark machine; the matrix
    products are most of what is left). The update rule is Fujimoto's, line for line:

    - critic: y = r + γ(1 − done)·min_k Q'_k(s', clip(π'(s') + clip(ε, ±c), ±1)),
      ε ~ N(0, σ²); loss Σ_k mean (Q_k(s, a) − y)²;
    - every ``policy_delay`` critic steps: actor loss −mean Q_1(s, π(s)), then Polyak
      averaging of all targets.
    """

    loss_names = ("critic_loss", "actor_loss")

    def __init__(self, config: TrainConfig, policy: TorchPolicy, rng: np.random.Generator):
        super().__init__(config, policy, rng)
        feature_dim, action_dim = policy.encoder.feature_dim, policy.action_dim
        assert config.learning_rate is not None
        self.feature_dim = feature_dim
        self.low_precision = config.matmul_precision == "bfloat16"
        self.actor = policy.actor
        self.critic = TwinQCritic(feature_dim, action_dim, config.hidden)
        self.target_actor = frozen_copy(self.actor)
        self.target_critic = frozen_copy(self.critic)
        self.actor_layers = linear_layers(self.actor)
        self.target_actor_layers = linear_layers(self.target_actor)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        allocate_gradients([*self.actor_params, *self.critic_params])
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

    def explore(self, feature: Tensor, step: int) -> np.ndarray:
        return gaussian_explore(self.policy, feature, self.config.exploration_noise, self.rng)

    def update(self, batch: Batch, step: int) -> None:
        with torch.no_grad():
            self._critic_step(batch)
            self.updates += 1
            if self.updates % self.config.policy_delay == 0:
                self._actor_step(batch)
                polyak_update(self.online, self.targets, self.config.tau)

    def td_target(self, batch: Batch) -> Tensor:
        """y [B, 1]: reward plus the discounted smaller target Q of the smoothed next action."""
        c = self.config
        noise = (
            torch.randn_like(batch.actions).mul_(c.policy_noise).clamp_(-c.noise_clip, c.noise_clip)
        )
        low = self.low_precision
        next_actions = actor_forward(self.target_actor_layers, batch.next_features, low).output
        next_actions = next_actions.add_(noise).clamp_(-1.0, 1.0)
        next_inputs = torch.cat((batch.next_features, next_actions), dim=1)
        next_q = twin_forward(self.target_critic, next_inputs, low).output
        smaller = torch.min(next_q[0], next_q[1])
        return torch.addcmul(batch.rewards, 1.0 - batch.dones, smaller, value=c.gamma)

    def _critic_step(self, batch: Batch) -> None:
        target = self.td_target(batch)
        inputs = torch.cat((batch.features, batch.actions), dim=1)
        trace = twin_forward(self.critic, inputs, self.low_precision)
        error = trace.output - target  # [2, B, 1]
        # loss = Σ_k mean_b error²; d loss/d q = 2·error/B
        twin_backward(self.critic, trace, error * (2.0 / error.shape[1]))
        self._apply_gradients(self.critic_optimizer, self.critic_params)
        self._log(0, error.pow(2).mean() * error.shape[0])

    def _actor_step(self, batch: Batch) -> None:
        trace = actor_forward(self.actor_layers, batch.features, self.low_precision)
        inputs = torch.cat((batch.features, trace.output), dim=1)
        grad_q = -1.0 / inputs.shape[0]  # loss = −mean Q_1
        q, grad_actions = q_input_gradient(
            self.critic, inputs, grad_q, 0, self.low_precision, first_column=self.feature_dim
        )
        actor_backward(self.actor_layers, trace, grad_actions)
        self._apply_gradients(self.actor_optimizer, self.actor_params)
        self._log(1, -q.mean())

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "qf1" in state and "critic" not in state:
            raise ValueError(
                "this checkpoint holds TD3's critics as two networks (qf1, qf2), the layout "
                "of an earlier robotkit; this one keeps them stacked and cannot resume it: "
                "start a new run (its policy still loads, exports and runs)"
            )
        super().load_state_dict(state)
