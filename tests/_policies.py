"""Stand-in acting policies with the trainer's ``TorchPolicy`` interface, for export tests.

They are built from plain torch modules, exactly as ``robotkit.agents.policy`` documents the
contract: observation normalisation, a frozen ``nn.GRU`` (``bias=False``, one step), the
actor, and the action scale and bias as buffers. Weights are random but seeded, and the
recurrent weights are scaled up so that the hidden state really matters to the action.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, cast

import torch
from torch import nn

if TYPE_CHECKING:
    from robotkit.agents.policy import TorchPolicy

ALGO_STATES: dict[str, tuple[str, ...]] = {
    "td3": (),
    "ddpg": (),
    "sac": (),
    "r-td3": ("hidden",),
    "ra-td3": ("hidden", "previous_action"),
    "stack-td3": ("observation_stack",),
    "dqn": (),
    "r-dqn": ("hidden",),
}


def discrete_steps(robot: str) -> list[float]:
    """The robot's discrete action table, as a trained policy records it."""
    from robotkit.robots import get_robot

    return list(get_robot(robot).discrete_steps)


class StandInPolicy(nn.Module):
    """A deterministic one-step policy with the trainer's interface (see module docstring)."""

    observation_mean: torch.Tensor
    observation_std: torch.Tensor
    action_scale: torch.Tensor
    action_bias: torch.Tensor

    def __init__(
        self,
        algo: str = "r-td3",
        robot: str = "pendulum",
        observation_dim: int = 6,
        action_dim: int = 1,
        hidden_size: int = 128,
        num_layers: int = 3,
        actor_sizes: tuple[int, ...] = (256, 256),
        stack: int = 4,
        seed: int = 0,
    ) -> None:
        super().__init__()
        generator = torch.Generator().manual_seed(seed)
        self.robot = robot
        self.algo = algo
        self.discrete = algo.endswith("dqn")
        self.observation_dim = observation_dim
        self.action_dim = action_dim
        self.state_names = ALGO_STATES[algo]
        self.hidden_size = hidden_size
        self.num_layers = num_layers
        self.stack = stack
        self.register_buffer("observation_mean", torch.randn(observation_dim, generator=generator))
        self.register_buffer(
            "observation_std", 0.5 + torch.rand(observation_dim, generator=generator)
        )
        self.register_buffer("action_scale", torch.full((action_dim,), 0.9))
        self.register_buffer("action_bias", torch.full((action_dim,), 0.05))

        self.encoder: nn.GRU | None = None
        features = observation_dim
        if "hidden" in self.state_names:
            encoder_input = observation_dim + (action_dim if algo.startswith("ra-") else 0)
            self.encoder = nn.GRU(encoder_input, hidden_size, num_layers, bias=False)
            for parameter in self.encoder.parameters():
                nn.init.normal_(parameter, std=1.5 / hidden_size**0.5, generator=generator)
                parameter.requires_grad_(False)
            features += hidden_size
        elif self.state_names == ("observation_stack",):
            features = observation_dim * stack

        layers: list[nn.Module] = []
        for size in actor_sizes:
            layers += [nn.Linear(features, size), nn.ReLU()]
            features = size
        layers.append(nn.Linear(features, action_dim))
        self.actor = nn.Sequential(*layers)
        for parameter in self.actor.parameters():
            nn.init.normal_(parameter, std=1.0 / parameter.shape[-1] ** 0.5, generator=generator)

    def initial_state(self, batch: int = 1) -> tuple[torch.Tensor, ...]:
        shapes = {
            "hidden": (self.num_layers, batch, self.hidden_size),
            "previous_action": (batch, self.action_dim),
            "observation_stack": (batch, self.stack * self.observation_dim),
        }
        return tuple(torch.zeros(shapes[name]) for name in self.state_names)

    def forward(self, observation: torch.Tensor, *state: torch.Tensor) -> tuple[torch.Tensor, ...]:
        x = (observation - self.observation_mean) / self.observation_std
        new_state: tuple[torch.Tensor, ...] = ()
        if self.encoder is not None:
            hidden = state[0]
            encoder_input = torch.cat([state[1], x], dim=-1) if len(state) > 1 else x
            output, hidden = self.encoder(encoder_input.unsqueeze(0), hidden)
            features = torch.cat([x, output[0]], dim=-1)
            new_state = (hidden,)
        elif self.state_names == ("observation_stack",):
            features = torch.cat([state[0][:, self.observation_dim :], x], dim=1)
            new_state = (features,)
        else:
            features = x
        out = self.actor(features)
        if self.discrete:
            return (out, *new_state)
        unit_action = torch.tanh(out)
        if self.algo.startswith("ra-"):
            new_state = (*new_state, unit_action)
        return (unit_action * self.action_scale + self.action_bias, *new_state)

    def metadata(self) -> dict[str, str]:
        return {
            "robot": self.robot,
            "algo": self.algo,
            "discrete": json.dumps(self.discrete),
            "observation_layout": json.dumps([f"obs{i}" for i in range(self.observation_dim)]),
            "normalisation": json.dumps(
                {"mean": self.observation_mean.tolist(), "std": self.observation_std.tolist()}
            ),
            "state_names": json.dumps(list(self.state_names)),
            "encoder_hash": "sha256:stand-in" if self.encoder is not None else "",
            "robotkit_version": "0.1.0",
            "run_dir": "stand-in-run",
            **({"discrete_steps": json.dumps(discrete_steps(self.robot))} if self.discrete else {}),
        }


def stand_in(algo: str = "r-td3", **options: object) -> StandInPolicy:
    """A stand-in policy in eval mode."""
    policy = StandInPolicy(algo, **options)  # type: ignore[arg-type]
    return policy.eval()


def make_policy(algo: str = "r-td3", seed: int = 0, robot: str = "pendulum") -> TorchPolicy:
    """The trainer's policy for ``algo`` on ``robot`` with seeded random actor weights
    (the pendulum stand-in where the trainer's package is absent)."""
    try:
        from robotkit.agents.policy import build_policy
        from robotkit.train.config import TrainConfig
    except ImportError:
        stand = stand_in(algo, action_dim=5 if algo.endswith("dqn") else 1, seed=seed)
        return cast("TorchPolicy", stand)
    torch.manual_seed(seed)
    return build_policy(TrainConfig(robot=robot, algo=algo, seed=seed).resolved()).eval()


def make_run_dir(path: Path, algo: str = "r-td3", seed: int = 0, robot: str = "pendulum") -> Path:
    """A run directory as training leaves it (config, encoder, one checkpoint), without
    training: the checkpoint holds a freshly initialised policy."""
    from robotkit.agents.policy import build_policy
    from robotkit.train.config import TrainConfig
    from robotkit.train.rundir import RunDir

    config = TrainConfig(robot=robot, algo=algo, seed=seed).resolved()
    run = RunDir.create(path, config)
    torch.manual_seed(seed)
    policy = build_policy(config, run_name=run.name)
    if "hidden" in policy.state_names:
        run.save_encoder(policy.encoder)  # type: ignore[arg-type]
    run.save_checkpoint(1000, policy, {}, {"step": 1000}, lambda folder: folder.mkdir())
    return path
