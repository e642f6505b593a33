"""What every update rule shares: optimisers, gradient clipping, Polyak averaging, state."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar

import numpy as np
import torch
from torch import Tensor, nn

from robotkit.agents.batch import Batch
from robotkit.agents.exploration import NoiseProcess, make_noise
from robotkit.agents.fast.foreach import hard_update, polyak_update
from robotkit.agents.policy import TorchPolicy
from robotkit.agents.settings import AgentSettings
from robotkit.robots import get_robot

ModuleT = TypeVar("ModuleT", bound=nn.Module)


def adam(params: Iterable[Tensor], lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel where this torch has it on CPU (fewest ops), else foreach."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):  # pragma: no cover - older torch
        return torch.optim.Adam(params, lr=lr, foreach=True)


def frozen_copy(module: ModuleT) -> ModuleT:
    """A deep copy with gradients off (a target network)."""
    target = copy.deepcopy(module)
    target.requires_grad_(False)
    return target


class Agent:
    """Base of the update rules. A subclass builds its networks in ``__init__``, names the
    objects whose state a checkpoint must hold in ``self.parts``, and writes
    :meth:`explore` and :meth:`update`. Losses are summed as tensors (no ``.item()`` in
    the hot path) and read once per log line by :meth:`pop_losses`."""

    loss_names: tuple[str, ...] = ()

    def __init__(self, config: AgentSettings, policy: TorchPolicy, rng: np.random.Generator):
        self.config = config
        self.policy = policy
        self.rng = rng
        self.updates = 0
        self.parts: dict[str, Any] = {}
        # one 0-d tensor per loss: adding into it is one small kernel (indexing a vector of
        # sums in place costs several), and the counts are plain ints
        self._loss_sums = [torch.zeros(()) for _ in self.loss_names]
        self._loss_counts = [0 for _ in self.loss_names]
        self.exploration: NoiseProcess | None = None
        """The noise :meth:`explore` adds (TD3, DDPG), reset at each episode's start."""

    def start_episode(self) -> None:
        """The loop starts a new episode (coloured exploration noise starts afresh)."""
        if self.exploration is not None:
            self.exploration.reset()

    # -- what a subclass writes ---------------------------------------------------------------

    def explore(self, feature: Tensor, step: int) -> np.ndarray | int:
        """The action to send while collecting (policy units), given the feature [1, F]."""
        raise NotImplementedError

    def update(self, batch: Batch, step: int) -> None:
        """One gradient step on ``batch``."""
        raise NotImplementedError

    # -- shared helpers -------------------------------------------------------------------

    def _clip(self, params: Sequence[Tensor]) -> None:
        if self.config.grad_clip:
            nn.utils.clip_grad_norm_(params, self.config.grad_clip, foreach=True)

    def _gradient_step(
        self, optimizer: torch.optim.Optimizer, loss: Tensor, params: Sequence[Tensor]
    ) -> None:
        """One optimiser step on ``loss``: fresh gradients, clipped (``grad_clip``), applied."""
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self._apply_gradients(optimizer, params)

    def _apply_gradients(self, optimizer: torch.optim.Optimizer, params: Sequence[Tensor]) -> None:
        """Clip the gradients in ``params``' ``.grad`` (``grad_clip``) and take the step."""
        self._clip(params)
        optimizer.step()

    def _log(self, index: int, loss: Tensor) -> None:
        self._loss_sums[index].add_(loss.detach())
        self._loss_counts[index] += 1

    def pop_losses(self) -> dict[str, float]:
        """Mean of each loss since the last call (NaN where none was computed)."""
        means = {}
        for name, total, count in zip(
            self.loss_names, self._loss_sums, self._loss_counts, strict=True
        ):
            means[name] = float(total) / count if count else math.nan
            total.zero_()
        self._loss_counts = [0 for _ in self.loss_names]
        return means

    def state_dict(self) -> dict[str, Any]:
        state = {name: part.state_dict() for name, part in self.parts.items()}
        state["updates"] = self.updates
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        missing = sorted(set(self.parts) - set(state))
        if missing:
            raise ValueError(
                f"this checkpoint's {type(self).__name__} state lacks {', '.join(missing)} (it "
                f"holds {', '.join(sorted(k for k in state if k != 'updates'))}): an earlier "
                "robotkit's layout, which this one cannot resume; start a new run (its policy "
                "still loads, exports and runs)"
            )
        for name, part in self.parts.items():
            part_state = state[name]
            if isinstance(part, torch.optim.Optimizer):
                # an optimiser keeps the state tensors it is given (``state_dict`` hands out
                # the live ones): load copies, so that where they came from keeps its own
                part_state = copy.deepcopy(part_state)
            part.load_state_dict(part_state)
        self.updates = int(state["updates"])


def exploration_for(
    config: AgentSettings, action_dim: int, rng: np.random.Generator
) -> NoiseProcess:
    """The exploration noise ``config`` asks for (its kind and per-step std), drawing from
    ``rng``; pink noise makes one sequence per episode of the robot's length."""
    episode_steps = get_robot(config.robot).max_episode_steps
    return make_noise(config.exploration, config.exploration_noise, action_dim, rng, episode_steps)


def noisy_action(
    actor: Callable[[np.ndarray], np.ndarray], feature: Tensor, noise: NoiseProcess
) -> np.ndarray:
    """π(feature) plus one step of ``noise``, clipped to [-1, 1] (TD3, DDPG); π is
    ``actor`` on the feature's one row (a :class:`~robotkit.agents.fast.numpy_actor.NumpyActor`)."""
    action = actor(feature.numpy()[0])
    clipped: np.ndarray = np.clip(action + noise.sample(), -1.0, 1.0)
    return clipped


__all__ = [
    "Agent",
    "adam",
    "exploration_for",
    "frozen_copy",
    "hard_update",
    "noisy_action",
    "polyak_update",
]  # polyak_update and hard_update live in robotkit.agents.fast.foreach
