"""The kit's TD3 against Stable-Baselines3's, part by part (issue #31).

SB3 is the reference users compare with: with the same weights, batches and target noise
its update must give the kit's weights, and with the same actions its collection loop
must store the kit's transitions (what is bootstrapped at the 500-step time limit, what
is stored across the twin's 2 s stop between episodes, the observation scaling).
``bench/peer.py`` trains both side by side.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3.common.type_aliases import ReplayBufferSamples  # noqa: E402

from robotkit.agents.batch import Batch  # noqa: E402
from robotkit.agents.fast.layout import stacked_to_linear  # noqa: E402
from robotkit.agents.policy import build_policy, observation_normalisation  # noqa: E402
from robotkit.agents.registry import make_agent  # noqa: E402
from robotkit.robots import get_robot  # noqa: E402
from robotkit.train.config import TrainConfig  # noqa: E402
from robotkit.train.loop import Trainer  # noqa: E402

HIDDEN = (64, 64)


def scaled_pendulum(device: str = "twin") -> gym.Env[Any, Any]:
    """The pendulum env as the kit's policy sees it: ``typical`` scaling (the default)."""
    mean, std = observation_normalisation(get_robot("pendulum"), "typical")
    env = gym.make("robotkit/Pendulum-v0", device=device)
    space = env.observation_space
    assert isinstance(space, gym.spaces.Box)
    box = gym.spaces.Box((space.low - mean) / std, (space.high - mean) / std, dtype=np.float32)
    return gym.wrappers.TransformObservation(
        env, lambda o: ((o - mean) / std).astype(np.float32), box
    )


def sb3_td3(env: gym.Env[Any, Any], **options: Any) -> Any:
    return sb3.TD3(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        batch_size=64,
        policy_kwargs={"net_arch": list(HIDDEN)},
        device="cpu",
        seed=0,
        **options,
    )


def linears(module: Any) -> list[Any]:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def largest_difference(a: Any, b: Any) -> float:
    with torch.no_grad():
        return float((a - b).abs().max())


def kit_critic_layers(agent: Any, copy_index: int) -> list[tuple[Any, Any]]:
    """One critic's (weight, bias) per layer in ``nn.Linear``'s layout, either path."""
    if hasattr(agent, "reference"):  # --fast-path off
        critic = (agent.reference.critic1, agent.reference.critic2)[copy_index]
        return [(m.weight, m.bias) for m in linears(critic)]
    return [stacked_to_linear(w, b, copy_index) for w, b in agent.critic.layers]


def copy_kit_weights_into(model: Any, agent: Any) -> None:
    with torch.no_grad():
        for kit, ours, target in zip(
            linears(agent.policy.actor),
            linears(model.actor.mu),
            linears(model.actor_target.mu),
            strict=True,
        ):
            for layer in (ours, target):
                layer.weight.copy_(kit.weight)
                layer.bias.copy_(kit.bias)
        for index, (q, q_target) in enumerate(
            zip(model.critic.q_networks, model.critic_target.q_networks, strict=True)
        ):
            for (weight, bias), ours, target in zip(
                kit_critic_layers(agent, index), linears(q), linears(q_target), strict=True
            ):
                for layer in (ours, target):
                    layer.weight.copy_(weight)
                    layer.bias.copy_(bias)


def random_batches(count: int, rows: int = 64) -> list[Batch]:
    generator = torch.Generator().manual_seed(1)
    return [
        Batch(
            features=torch.randn(rows, 6, generator=generator),
            actions=torch.rand(rows, 1, generator=generator) * 2 - 1,
            rewards=-torch.rand(rows, 1, generator=generator) * 10,
            next_features=torch.randn(rows, 6, generator=generator),
            dones=(torch.rand(rows, 1, generator=generator) < 0.05).float(),
        )
        for _ in range(count)
    ]


@pytest.mark.parametrize(("fast_path", "tolerance"), [(False, 0.0), (True, 1e-6)])
def test_td3_update_is_sb3s(fast_path: bool, tolerance: float) -> None:
    """Same weights, batches and target noise: the autograd reference lands on SB3's
    weights bit for bit, the hand-written path within float32 rounding (its sums run in
    another order; over hundreds of updates Adam amplifies that as any perturbation). Both in
    float32: where the CPU has native bfloat16 (AMX, AVX512-BF16) the fast path's auto
    precision is bfloat16, whose first Adam steps already part from SB3's by ±lr."""
    config = TrainConfig(
        algo="td3", hidden=HIDDEN, fast_path=fast_path, matmul_precision="float32"
    ).resolved()
    torch.manual_seed(0)
    agent = make_agent(config, build_policy(config), np.random.default_rng(0))
    model = sb3_td3(scaled_pendulum(), buffer_size=10)
    copy_kit_weights_into(model, agent)
    batches = random_batches(6)
    queue = iter(batches)

    def sample(batch_size: int, env: Any = None) -> ReplayBufferSamples:
        b = next(queue)
        return ReplayBufferSamples(b.features, b.actions, b.next_features, b.dones, b.rewards)

    model.replay_buffer.sample = sample
    model._setup_learn(total_timesteps=1)
    for index, batch in enumerate(batches):
        torch.manual_seed(100 + index)  # the target smoothing noise of both
        agent.update(batch, index)
        torch.manual_seed(100 + index)
        model.train(gradient_steps=1, batch_size=64)
    for kit, ours in zip(linears(agent.policy.actor), linears(model.actor.mu), strict=True):
        assert largest_difference(kit.weight, ours.weight) <= tolerance
    for index, q in enumerate(model.critic.q_networks):
        for (weight, _), ours in zip(kit_critic_layers(agent, index), linears(q), strict=True):
            assert largest_difference(weight, ours.weight) <= tolerance


@pytest.mark.parametrize("device", ["twin", "twin://hardware"])
def test_trainer_stores_the_transitions_sb3_stores(tmp_path: Path, device: str) -> None:
    """Given the kit's actions, SB3's loop stores the kit's transitions: the same features,
    next features and rewards, time-limit ends bootstrapped (not terminal) in both, and the
    next episode starting where the 2 s stop left the pendulum. On the hardware preset too
    (its delays, deadband, gear play, supply sag and noise drawn alike): issue #31."""
    steps = 1_100  # two 500-step episodes and part of a third
    config = TrainConfig(
        algo="td3", steps=steps, warmup_steps=steps, hidden=HIDDEN, buffer_size=2_000,
        eval_interval=10**6, checkpoint_interval=10**6, device=device,
    )  # fmt: skip
    trainer = Trainer(config, tmp_path / "run")
    trainer.run_training()
    replay = trainer.replay
    rows = replay.transitions_of_rows()
    assert len(rows) == steps
    kit_actions = replay.actions[rows]

    model = sb3_td3(scaled_pendulum(device), buffer_size=2_000, learning_starts=10**6)
    actions = iter(kit_actions)

    def sample_action(*_: Any, **__: Any) -> tuple[np.ndarray, np.ndarray]:
        action = next(actions)[None]
        return action, action

    model._sample_action = sample_action
    model.learn(total_timesteps=steps)
    buffer = model.replay_buffer
    np.testing.assert_allclose(buffer.observations[:steps, 0], replay.features[rows], atol=1e-6)
    np.testing.assert_allclose(
        buffer.next_observations[:steps, 0], replay.features[rows + 1], atol=1e-6
    )
    np.testing.assert_allclose(buffer.rewards[:steps, 0], replay.rewards[rows, 0], rtol=1e-6)
    sb3_terminal = buffer.dones[:steps, 0] * (1 - buffer.timeouts[:steps, 0])
    np.testing.assert_array_equal(sb3_terminal, replay.terminated[rows, 0])
    episode_ends = np.flatnonzero(buffer.dones[:steps, 0])
    assert list(episode_ends) == [499, 999]
    assert not replay.terminated[rows].any()  # both bootstrap at the time limit
