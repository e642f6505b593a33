"""The acting policy of a trained run, as one traceable ``torch.nn.Module``."""

from __future__ import annotations

import json

import numpy as np
import torch
from torch import Tensor, nn

from robotkit._version import __version__
from robotkit.agents.algorithms import get_algo
from robotkit.agents.encoder import (
    Encoder,
    GRUEncoder,
    GRUSpec,
    IdentityEncoder,
    StackEncoder,
)
from robotkit.agents.networks import (
    DeterministicActor,
    GaussianActor,
    QNetwork,
    first_linear,
    init_first_layer,
)
from robotkit.agents.settings import AgentSettings
from robotkit.robots import RobotSpec, get_robot


class TorchPolicy(nn.Module):
    """The deterministic acting policy, one env step at a time.

    Contract (``robotkit.export`` and ``robotkit.runtime`` rely on it):

    - It holds, in order of use: observation normalisation (buffers ``obs_mean``,
      ``obs_std``: ``x = (observation - obs_mean) / obs_std``), the frozen feature encoder
      (a GRU with ``bias=False`` stepped with sequence length 1, a stack of observations, or
      nothing), the actor (or the Q-network), and ``action_scale``/``action_bias`` buffers
      (CleanRL style), so actions come out in the robot's action units.
    - Attributes: ``robot: str``, ``algo: str``, ``discrete: bool``,
      ``observation_dim: int``, ``action_dim: int`` (discrete: the number of actions),
      ``state_names: tuple[str, ...]``: ``("hidden",)`` for r-td3/r-dqn,
      ``("hidden", "previous_action")`` for ra-td3, ``("observation_stack",)`` for
      stack-td3, ``()`` for td3/sac/ddpg/dqn.
    - ``initial_state(batch=1)`` returns the state tensors (zeros, float32) in that order:
      ``hidden`` is ``[layers, B, hidden]``, ``previous_action`` ``[B, action_dim]`` (in
      [-1, 1] policy units), ``observation_stack`` ``[B, k * observation_dim]``.
    - ``forward(observation[B, observation_dim], *state) -> (action, *new_state)``; the
      action is float32 ``[B, action_dim]`` for continuous algorithms, and for discrete
      ones (dqn, r-dqn) the Q-values ``[B, n_actions]`` (the exporter adds the argmax).
      Only plain torch ops, so ``torch.onnx.export`` can trace it.
    - ``metadata() -> dict[str, str]``: robot, algo, observation layout, normalisation
      (mean/std as JSON), encoder hash, robotkit version, run directory name, and for
      discrete policies the action table (``discrete_steps``, JSON).
    """

    def __init__(
        self,
        robot: RobotSpec,
        algo: str,
        encoder: Encoder,
        actor: nn.Module,
        obs_mean: np.ndarray,
        obs_std: np.ndarray,
        encoder_hash: str = "",
        run_name: str = "",
    ) -> None:
        super().__init__()
        self.obs_mean: Tensor
        self.obs_std: Tensor
        self.action_scale: Tensor
        self.action_bias: Tensor
        info = get_algo(algo)
        self.robot = robot.name
        self.algo = algo
        self.discrete = info.discrete
        self.observation_dim = robot.observation_dim
        self.action_dim = len(robot.discrete_actions) if info.discrete else robot.action_dim
        self.discrete_steps = robot.discrete_steps if info.discrete else ()
        """The command change of each discrete action (the run's, checked against the
        robot's table before a run's policy is built), empty when continuous."""
        self.state_names: tuple[str, ...] = tuple(encoder.state_names)
        self.observation_names = tuple(f.name for f in robot.observation_fields)
        self.encoder_hash = encoder_hash
        self.run_name = run_name
        self.encoder: Encoder = encoder
        self.actor: nn.Module = actor
        self.register_buffer("obs_mean", torch.as_tensor(obs_mean, dtype=torch.float32))
        self.register_buffer("obs_std", torch.as_tensor(obs_std, dtype=torch.float32))
        # the policy acts in [-1, 1]; the env's bounds (every robot's are [-1, 1], hence
        # scale 1 and bias 0; a Gymnasium task's are its action box) map it onto the env's
        low, high = robot.action_bounds()
        self.register_buffer("action_scale", torch.as_tensor((high - low) / 2))
        self.register_buffer("action_bias", torch.as_tensor((high + low) / 2))

    def initial_state(self, batch: int = 1) -> tuple[Tensor, ...]:
        return self.encoder.initial_state(batch)

    def normalise(self, observation: Tensor) -> Tensor:
        return (observation - self.obs_mean) / self.obs_std

    def forward(self, observation: Tensor, *state: Tensor) -> tuple[Tensor, ...]:
        feature, new_state = self.encoder(self.normalise(observation), state)
        out = self.actor(feature)
        if self.discrete:
            return (out, *new_state)
        new_state = self.encoder.observe_action(new_state, out)
        return (out * self.action_scale + self.action_bias, *new_state)

    def metadata(self) -> dict[str, str]:
        return {
            "robot": self.robot,
            "algo": self.algo,
            "discrete": json.dumps(self.discrete),
            "observation_layout": json.dumps(list(self.observation_names)),
            "normalisation": json.dumps(
                {"mean": self.obs_mean.tolist(), "std": self.obs_std.tolist()}
            ),
            "state_names": json.dumps(list(self.state_names)),
            "encoder_hash": self.encoder_hash,
            "robotkit_version": __version__,
            "torch_version": torch.version.__version__,
            "run_dir": self.run_name,
            **({"discrete_steps": json.dumps(list(self.discrete_steps))} if self.discrete else {}),
        }


def observation_normalisation(robot: RobotSpec, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std such that ``(obs - mean) / std`` maps each field's bounds to [-1, 1]
    (``bounds``), each field's operating range to [-1, 1] (``typical``: the spec's
    ``ObservationField.typical``, so that a velocity capped far below its sensor bound is
    not squashed near zero), or the identity (``none``)."""
    if mode == "none":
        return np.zeros(robot.observation_dim, np.float32), np.ones(
            robot.observation_dim, np.float32
        )
    if mode not in ("bounds", "typical"):
        raise ValueError(f"unknown observation normalisation {mode!r} (bounds, typical, none)")
    low, high = robot.observation_low, robot.observation_high
    centre = ((high + low) / 2).astype(np.float32)
    if mode == "typical":
        return centre, robot.observation_typical
    return centre, ((high - low) / 2).astype(np.float32)


def build_encoder(config: AgentSettings, robot: RobotSpec) -> Encoder:
    """A fresh encoder for ``config`` (a GRU is initialised from ``encoder_seed``)."""
    kind = get_algo(config.algo).encoder
    if kind == "none":
        return IdentityEncoder(robot.observation_dim)
    if kind == "stack":
        return StackEncoder(robot.observation_dim, config.stack_k)
    with_action = kind == "gru-action"
    action_dim = robot.action_dim if with_action else 0
    return GRUEncoder(
        GRUSpec(
            input_dim=robot.observation_dim + action_dim,
            hidden=config.encoder_hidden,
            layers=config.encoder_layers,
            with_action=with_action,
            action_dim=action_dim,
            recurrent_scale=config.recurrent_scale,
            input_scale=config.encoder_input_scale,
            seed=config.encoder_seed if config.encoder_seed is not None else config.seed,
        )
    )


def build_policy(
    config: AgentSettings,
    encoder: Encoder | None = None,
    run_name: str = "",
) -> TorchPolicy:
    """The policy of a resolved ``config``, with fresh actor weights (the global RNG)."""
    robot = get_robot(config.robot)
    info = get_algo(config.algo)
    encoder = encoder if encoder is not None else build_encoder(config, robot)
    actor: nn.Module
    if info.family == "dqn":
        actor = QNetwork(encoder.feature_dim, len(robot.discrete_actions), config.hidden)
    elif info.family == "sac":
        actor = GaussianActor(encoder.feature_dim, robot.action_dim, config.hidden)
    else:
        actor = DeterministicActor(encoder.feature_dim, robot.action_dim, config.hidden)
    init_first_layer(first_linear(actor).weight, config.feature_init, encoder)
    if config.observation_norm is None:
        raise ValueError("build_policy needs a resolved config (TrainConfig.resolved())")
    mean, std = observation_normalisation(robot, config.observation_norm)
    digest = encoder.content_hash() if isinstance(encoder, GRUEncoder) else ""
    return TorchPolicy(robot, config.algo, encoder, actor, mean, std, digest, run_name)
