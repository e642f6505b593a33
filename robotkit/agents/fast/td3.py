"""TD3's fast path (``--fast-path on``, the default): the update of
:mod:`robotkit.agents.td3` with its gradients written by hand, both critics in one stacked
network, its own Adam, products optionally in bfloat16 and the whole step optionally
compiled. ``tests/test_reference.py`` holds it to the autograd TD3 step for step."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from robotkit.agents.base import Agent, exploration_for, frozen_copy, noisy_action, polyak_update
from robotkit.agents.batch import Batch
from robotkit.agents.exploration import NoiseProcess
from robotkit.agents.fast.adam import AdamSettings, AdamTensors, adam_step, adam_tensors
from robotkit.agents.fast.compiled import CompiledStep, CompileProbe, UpdateCompileError
from robotkit.agents.fast.gradients import (
    Dense,
    TwinQCritic,
    actor_forward,
    actor_gradients,
    linear_layers,
    q_input_gradient,
    twin_forward,
    twin_gradients,
)
from robotkit.agents.fast.numpy_actor import NumpyActor
from robotkit.agents.networks import init_first_layer
from robotkit.agents.policy import TorchPolicy
from robotkit.agents.settings import AgentSettings

logger = logging.getLogger(__name__)


class TD3Tensors(NamedTuple):
    """Every tensor one TD3 update reads or writes (the modules' own parameters)."""

    actor: list[Dense]
    critic: list[Dense]
    target_actor: list[Dense]
    target_critic: list[Dense]
    actor_adam: AdamTensors
    critic_adam: AdamTensors


def _flat(layers: Sequence[Dense]) -> list[Tensor]:
    """The tensors of ``layers`` as (weight, bias, weight, bias, ...)."""
    return [tensor for layer in layers for tensor in layer]


def _param_order(layers: list[Dense], params: list[Tensor]) -> list[int]:
    """For each of ``params`` (an optimiser's order), its index in :func:`_flat` order."""
    flat = _flat(layers)
    return [next(i for i, t in enumerate(flat) if t is p) for p in params]


@dataclass(frozen=True)
class TD3Steps:
    """TD3's two update steps as functions of :class:`TD3Tensors` and a batch: the code that
    ``torch.compile`` compiles with ``TrainConfig.compile_update``, and that runs eagerly
    otherwise. Everything here is fixed for a run (Python constants to the compiler)."""

    gamma: float
    tau: float
    policy_noise: float
    noise_clip: float
    low_precision: bool
    feature_dim: int
    actor_adam: AdamSettings
    critic_adam: AdamSettings
    actor_order: tuple[int, ...]
    critic_order: tuple[int, ...]

    def td_target(self, t: TD3Tensors, batch: Batch, noise: Tensor) -> Tensor:
        """y [B, 1]: reward plus the discounted smaller target Q of the smoothed next action
        (``noise`` ~ N(0, 1) [B, action_dim], scaled and clipped here)."""
        smoothing = (noise * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
        low = self.low_precision
        next_actions = actor_forward(t.target_actor, batch.next_features, low).output
        next_actions = (next_actions + smoothing).clamp(-1.0, 1.0)
        next_inputs = torch.cat((batch.next_features, next_actions), dim=1)
        next_q = twin_forward(t.target_critic, next_inputs, low).output
        smaller = torch.min(next_q[0], next_q[1])
        return torch.addcmul(batch.rewards, 1.0 - batch.dones, smaller, value=self.gamma)

    def critic_step(self, t: TD3Tensors, batch: Batch, noise: Tensor) -> Tensor:
        """One Adam step of both critics on Σ_k mean (Q_k(s, a) − y)²; returns that loss."""
        target = self.td_target(t, batch, noise)
        inputs = torch.cat((batch.features, batch.actions), dim=1)
        trace = twin_forward(t.critic, inputs, self.low_precision)
        error = trace.output - target  # [2, B, 1]
        # loss = Σ_k mean_b error²; d loss/d q = 2·error/B
        grads = twin_gradients(t.critic, trace, error * (2.0 / error.shape[1]))
        order = self.critic_order
        adam_step(
            _ordered(t.critic, order), t.critic_adam, _ordered(grads, order), self.critic_adam
        )
        return error.pow(2).mean() * error.shape[0]

    def actor_step(self, t: TD3Tensors, batch: Batch) -> Tensor:
        """One Adam step of the actor on −mean Q_1(s, π(s)), then Polyak averaging of every
        target; returns the actor loss."""
        trace = actor_forward(t.actor, batch.features, self.low_precision)
        inputs = torch.cat((batch.features, trace.output), dim=1)
        q, grad_actions = q_input_gradient(
            t.critic,
            inputs,
            -1.0 / inputs.shape[0],  # loss = −mean Q_1
            0,
            self.low_precision,
            first_column=self.feature_dim,
        )
        grads = actor_gradients(t.actor, trace, grad_actions)
        order = self.actor_order
        adam_step(_ordered(t.actor, order), t.actor_adam, _ordered(grads, order), self.actor_adam)
        online, targets = _flat((*t.actor, *t.critic)), _flat((*t.target_actor, *t.target_critic))
        polyak_update(online, targets, self.tau)
        return -q.mean()

    def critic_and_actor_step(
        self, t: TD3Tensors, batch: Batch, noise: Tensor
    ) -> tuple[Tensor, Tensor]:
        """:meth:`critic_step`, then :meth:`actor_step` (on the updated critic)."""
        return self.critic_step(t, batch, noise), self.actor_step(t, batch)


def _ordered(layers: list[Dense], order: tuple[int, ...]) -> list[Tensor]:
    """The tensors of ``layers`` (parameters or their gradients) in an optimiser's order."""
    flat = _flat(layers)
    return [flat[i] for i in order]


class TD3(Agent):
    """Twin critics, delayed actor and target updates, target policy smoothing.

    The gradients are written out by hand (:mod:`robotkit.agents.fast.gradients`) instead of
    taken by autograd, both critics are one :class:`TwinQCritic`, and Adam is a function of
    tensors (:mod:`robotkit.agents.fast.adam`): an update is a plain function of tensors
    (:class:`TD3Steps`), which ``TrainConfig.compile_update`` hands to ``torch.compile`` to
    fuse its elementwise work into a few loops. The update rule is Fujimoto's, line for line:

    - critic: y = r + γ(1 − done)·min_k Q'_k(s', clip(π'(s') + clip(ε, ±c), ±1)),
      ε ~ N(0, σ²); loss Σ_k mean (Q_k(s, a) − y)²;
    - every ``policy_delay`` critic steps: actor loss −mean Q_1(s, π(s)), then Polyak
      averaging of all targets.
    """

    loss_names = ("critic_loss", "actor_loss")

    def __init__(self, config: AgentSettings, policy: TorchPolicy, rng: np.random.Generator):
        super().__init__(config, policy, rng)
        self.exploration: NoiseProcess = exploration_for(config, policy.action_dim, rng)
        feature_dim, action_dim = policy.encoder.feature_dim, policy.action_dim
        assert config.learning_rate is not None
        self.actor = policy.actor
        self.critic = TwinQCritic(feature_dim, action_dim, config.hidden)
        init_first_layer(self.critic.weights[0], config.feature_init, policy.encoder)
        self.target_actor = frozen_copy(self.actor)
        self.target_critic = frozen_copy(self.critic)
        # plain torch Adams: they hold the state (and its checkpoint format); adam_step steps
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), config.learning_rate)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), config.learning_rate)
        self.parts = {
            "actor": self.actor,
            "critic": self.critic,
            "target_actor": self.target_actor,
            "target_critic": self.target_critic,
            "actor_optimizer": self.actor_optimizer,
            "critic_optimizer": self.critic_optimizer,
        }
        actor_layers = linear_layers(self.actor)
        clip = config.grad_clip or 0.0
        self.steps = TD3Steps(
            gamma=config.gamma,
            tau=config.tau,
            policy_noise=config.policy_noise,
            noise_clip=config.noise_clip,
            low_precision=config.matmul_precision == "bfloat16",
            feature_dim=feature_dim,
            actor_adam=AdamSettings.of(self.actor_optimizer, clip),
            critic_adam=AdamSettings.of(self.critic_optimizer, clip),
            actor_order=tuple(_param_order(actor_layers, list(self.actor.parameters()))),
            critic_order=tuple(_param_order(self.critic.layers, list(self.critic.parameters()))),
        )
        self.tensors = self._gather_tensors()
        self._acting = NumpyActor(self.tensors.actor)
        self._critic_step: Callable[[TD3Tensors, Batch, Tensor], Tensor] = self.steps.critic_step
        self._both_steps: Callable[[TD3Tensors, Batch, Tensor], tuple[Tensor, Tensor]] = (
            self.steps.critic_and_actor_step
        )
        self._probe = CompileProbe(config.policy_delay) if config.compile_update is None else None
        """``--compile`` auto: timing eager against compiled updates, until it has decided."""
        self.compiled: bool | None = config.compile_update
        """Whether the updates run compiled (None: the probe has not decided yet)."""
        if config.compile_update:
            self._run_compiled()

    def _run_compiled(self) -> None:
        self._critic_step = CompiledStep(self.steps.critic_step)
        self._both_steps = CompiledStep(self.steps.critic_and_actor_step)

    def _run_eager(self) -> None:
        self._critic_step = self.steps.critic_step
        self._both_steps = self.steps.critic_and_actor_step

    def _gather_tensors(self) -> TD3Tensors:
        def detached(layers: list[Dense]) -> list[Dense]:
            return [(weight.detach(), bias.detach()) for weight, bias in layers]

        return TD3Tensors(
            actor=detached(linear_layers(self.actor)),
            critic=detached(self.critic.layers),
            target_actor=detached(linear_layers(self.target_actor)),
            target_critic=detached(self.target_critic.layers),
            actor_adam=adam_tensors(self.actor_optimizer),
            critic_adam=adam_tensors(self.critic_optimizer),
        )

    def explore(self, feature: Tensor, step: int) -> np.ndarray:
        """π(feature) plus N(0, σ²), clipped to [-1, 1]; π in numpy (:class:`NumpyActor`)."""
        return noisy_action(self._acting, feature, self.exploration)

    def update(self, batch: Batch, step: int) -> None:
        delayed = (self.updates + 1) % self.config.policy_delay == 0
        started = time.perf_counter()
        with torch.no_grad():
            noise = torch.randn_like(batch.actions)
            try:
                self._step(batch, noise, delayed)
            except UpdateCompileError as error:
                if self._probe is None:
                    raise
                self._decided(False, f"--compile auto: {error}; the updates run eagerly")
                self._step(batch, noise, delayed)  # the failed compile changed nothing
            self.updates += 1  # counted once done: an update that raised did not happen
        if self._probe is not None:
            self._probed(delayed, time.perf_counter() - started)

    def _step(self, batch: Batch, noise: Tensor, delayed: bool) -> None:
        if delayed:  # the delayed actor step too: one call (one compiled graph)
            critic_loss, actor_loss = self._both_steps(self.tensors, batch, noise)
            self._log(0, critic_loss)
            self._log(1, actor_loss)
        else:
            self._log(0, self._critic_step(self.tensors, batch, noise))

    def _probed(self, delayed: bool, seconds: float) -> None:
        assert self._probe is not None
        was_compiling = self._probe.compiling
        decision = self._probe.record(delayed, seconds)
        if decision is not None:
            self._decided(decision, self._probe.summary(decision))
        elif self._probe.compiling and not was_compiling:
            logger.info("--compile auto: compiling the update to time it (20-60 s)")
            self._run_compiled()

    def _decided(self, compiled: bool, message: str) -> None:
        """The probe's end: keep the form it chose, and say which (a failed compile warns)."""
        failed = self._probe is not None and not self._probe.compiled[0] + self._probe.compiled[1]
        self._probe = None
        self.compiled = compiled
        if not compiled:
            self._run_eager()
        (logger.warning if failed else logger.info)(message)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "qf1" in state and "critic" not in state:
            raise ValueError(
                "this checkpoint holds TD3's critics as two networks (qf1, qf2), the layout "
                "of an earlier robotkit; this one keeps them stacked and cannot resume it: "
                "start a new run (its policy still loads, exports and runs)"
            )
        super().load_state_dict(state)
        # loading replaced the optimisers' state; the parameters it copied into in place, so
        # the acting views (NumpyActor) still see them
        self.tensors = self._gather_tensors()
