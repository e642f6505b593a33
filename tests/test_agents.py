"""The acting policy's contract, the feature encoders and the update rules' parts."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from robotkit.agents.encoder import GRUEncoder, GRUSpec, StackEncoder  # noqa: E402
from robotkit.agents.policy import build_policy  # noqa: E402
from robotkit.agents.registry import ALGORITHMS, get_algo  # noqa: E402
from robotkit.train.config import TrainConfig  # noqa: E402

STATE_NAMES = {
    "td3": (),
    "r-td3": ("hidden",),
    "ra-td3": ("hidden", "previous_action"),
    "stack-td3": ("observation_stack",),
    "sac": (),
    "ddpg": (),
    "dqn": (),
    "r-dqn": ("hidden",),
}


@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_policy_contract(algo: str) -> None:
    policy = build_policy(TrainConfig(algo=algo).resolved()).eval()
    assert policy.robot == "pendulum"
    assert policy.algo == algo
    assert policy.discrete == get_algo(algo).discrete
    assert policy.observation_dim == 6
    assert policy.action_dim == (5 if policy.discrete else 1)
    assert policy.state_names == STATE_NAMES[algo]
    state = policy.initial_state(3)
    assert len(state) == len(policy.state_names)
    for part in state:
        assert part.dtype == torch.float32
        assert not part.any()
    out = policy(torch.zeros(3, 6), *state)
    assert len(out) == 1 + len(state)
    assert out[0].shape == (3, policy.action_dim)
    assert out[0].dtype == torch.float32
    for before, after in zip(state, out[1:], strict=True):
        assert before.shape == after.shape
    if not policy.discrete:
        assert out[0].abs().max() <= 1.0
    meta = policy.metadata()
    assert all(isinstance(v, str) for v in meta.values())
    for key in ("robot", "algo", "observation_layout", "normalisation", "encoder_hash"):
        assert key in meta
    assert json.loads(meta["observation_layout"])[0] == "pendulum_cos"
    assert len(json.loads(meta["normalisation"])["std"]) == 6
    assert meta["encoder_hash"].startswith("sha256:") == algo.startswith(("r-", "ra-"))
    # CleanRL-style buffers travel with the weights
    buffers = dict(policy.named_buffers())
    assert {"obs_mean", "obs_std", "action_scale", "action_bias"} <= set(buffers)


def test_encoder_is_frozen_and_seeded() -> None:
    a = GRUEncoder(GRUSpec(input_dim=6, seed=3))
    b = GRUEncoder(GRUSpec(input_dim=6, seed=3))
    c = GRUEncoder(GRUSpec(input_dim=6, seed=4))
    assert a.content_hash() == b.content_hash() != c.content_hash()
    assert not any(p.requires_grad for p in a.parameters())
    assert all(not name.startswith("bias") for name, _ in a.gru.named_parameters())
    assert a.gru.num_layers == 3 and a.gru.hidden_size == 128


def test_encoder_does_not_touch_the_global_rng() -> None:
    torch.manual_seed(0)
    expected = torch.rand(1)
    torch.manual_seed(0)
    GRUEncoder(GRUSpec(input_dim=6))
    assert torch.equal(torch.rand(1), expected)


def test_recurrent_scale_scales_only_recurrent_weights() -> None:
    one = GRUEncoder(GRUSpec(input_dim=6, recurrent_scale=1.0)).weight_arrays()
    half = GRUEncoder(GRUSpec(input_dim=6, recurrent_scale=0.5)).weight_arrays()
    for name in one:
        factor = 0.5 if name.startswith("weight_hh") else 1.0
        np.testing.assert_allclose(half[name], factor * one[name], rtol=1e-6)


def test_encoder_artefact_round_trip_is_bit_identical(tmp_path) -> None:
    encoder = GRUEncoder(GRUSpec(input_dim=7, with_action=True, action_dim=1, seed=5))
    digest = encoder.save(tmp_path)
    loaded = GRUEncoder.load(tmp_path)
    assert loaded.content_hash() == digest
    assert loaded.spec == encoder.spec
    x = torch.randn(4, 6)
    state = encoder.initial_state(4)
    state = encoder.observe_action(state, torch.randn(4, 1))
    for _ in range(5):
        fa, sa = encoder(x, state)
        fb, sb = loaded(x, state)
        assert torch.equal(fa, fb)
        state = sa
        assert all(torch.equal(p, q) for p, q in zip(sa, sb, strict=True))


def test_damaged_encoder_artefact_is_refused(tmp_path) -> None:
    encoder = GRUEncoder(GRUSpec(input_dim=6))
    encoder.save(tmp_path)
    weights = dict(np.load(tmp_path / "encoder.npz"))
    weights["weight_ih_l0"][0, 0] += 1e-3
    np.savez(tmp_path / "encoder.npz", **weights)
    with pytest.raises(ValueError, match="do not match their hash"):
        GRUEncoder.load(tmp_path)


def test_ra_input_is_previous_action_then_observation() -> None:
    encoder = GRUEncoder(GRUSpec(input_dim=7, with_action=True, action_dim=1, seed=1))
    x = torch.randn(2, 6)
    action = torch.tensor([[0.7], [-0.3]])
    state = encoder.observe_action(encoder.initial_state(2), action)
    feature, (hidden, previous) = encoder(x, state)
    expected_out, expected_hidden = encoder.gru(
        torch.cat((action, x), dim=1).unsqueeze(0), torch.zeros(3, 2, 128)
    )
    assert torch.equal(feature, torch.cat((x, expected_out[0]), dim=1))
    assert torch.equal(hidden, expected_hidden)
    assert torch.equal(previous, action)
    # the other order gives another encoding
    swapped, _ = encoder.gru(torch.cat((x[:, :1], action, x[:, 1:]), 1).unsqueeze(0))
    assert not torch.allclose(swapped[0], expected_out[0])


def test_ra_policy_remembers_its_own_action() -> None:
    policy = build_policy(TrainConfig(algo="ra-td3").resolved())
    action, _, previous = policy(torch.randn(1, 6), *policy.initial_state(1))
    assert torch.equal(previous, action)


def test_stack_encoder_keeps_the_last_k_oldest_first() -> None:
    encoder = StackEncoder(observation_dim=2, k=3)
    state = encoder.initial_state(1)
    for value in (1.0, 2.0, 3.0, 4.0):
        feature, state = encoder(torch.full((1, 2), value), state)
    assert feature.tolist() == [[2.0, 2.0, 3.0, 3.0, 4.0, 4.0]]


def test_observation_normalisation_maps_bounds_to_unit() -> None:
    policy = build_policy(TrainConfig(algo="td3", observation_norm="bounds").resolved())
    from robotkit.robots import get_robot

    spec = get_robot("pendulum")
    low = policy.normalise(torch.from_numpy(spec.observation_low))
    high = policy.normalise(torch.from_numpy(spec.observation_high))
    torch.testing.assert_close(low, -torch.ones(6))
    torch.testing.assert_close(high, torch.ones(6))
    raw = build_policy(TrainConfig(algo="td3", observation_norm="none").resolved())
    x = torch.randn(1, 6)
    assert torch.equal(raw.normalise(x), x)


def test_polyak_update() -> None:
    from robotkit.agents.base import polyak_update

    online = [torch.ones(3), torch.full((2,), 2.0)]
    target = [torch.zeros(3), torch.zeros(2)]
    polyak_update(online, target, 0.25)
    assert target[0].tolist() == [0.25] * 3
    assert target[1].tolist() == [0.5] * 2


def test_config_defaults_follow_the_algorithm() -> None:
    r = TrainConfig(algo="r-td3", robot="quadruped").resolved()  # the paper's clip there
    assert (r.grad_clip, r.batch_size, r.learning_rate, r.warmup_steps) == (0.1, 256, 3e-4, 25_000)
    assert TrainConfig(algo="td3").resolved().grad_clip == 0.0
    d = TrainConfig(algo="dqn", robot="gym:CartPole-v1").resolved()
    assert (d.batch_size, d.learning_rate, d.update_every) == (128, 2.5e-4, 10)  # CleanRL's
    assert TrainConfig(algo="dqn", robot="pendulum").resolved().update_every == 1  # measured
    assert TrainConfig(algo="r-td3", grad_clip=0.0).resolved().grad_clip == 0.0
    with pytest.raises(ValueError, match="unknown algorithm"):
        TrainConfig(algo="ppo").resolved()
    with pytest.raises(ValueError, match="batch-size"):
        TrainConfig(batch_size=0).resolved()
    config = TrainConfig(algo="sac", hidden=(32, 16)).resolved()
    assert TrainConfig.from_json(config.to_json()) == config


@pytest.mark.parametrize("algo", ["td3", "r-td3", "ra-td3", "stack-td3"])
def test_numpy_stepper_matches_the_torch_encoder(algo: str) -> None:
    encoder = build_policy(TrainConfig(algo=algo).resolved()).encoder
    stepper = encoder.numpy_stepper()
    rng = np.random.default_rng(0)
    state_np = stepper.initial_state()
    state = encoder.initial_state(1)
    worst = 0.0
    for _ in range(300):
        x = rng.uniform(-1, 1, 6).astype(np.float32)
        action = rng.uniform(-1, 1, 1).astype(np.float32)
        feature_np, state_np = stepper.step(x, state_np)
        with torch.inference_mode():
            feature, state = encoder(torch.from_numpy(x).unsqueeze(0), state)
        assert feature_np.dtype == np.float32
        worst = max(worst, float(np.abs(feature_np - feature[0].numpy()).max()))
        state_np = stepper.observe_action(state_np, action)
        state = encoder.observe_action(state, torch.from_numpy(action).unsqueeze(0))
    assert worst < 1e-5


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_an_agent_loaded_from_another_s_state_keeps_its_own_optimiser_state(algo: str) -> None:
    """``state_dict`` hands out the live optimiser state; loading it into a second agent and
    training that one must leave the first agent's Adam moments as they were."""
    from robotkit.agents.base import Agent
    from robotkit.train.loop import make_agent
    from robotkit.train.replay import Batch

    config = TrainConfig(algo=algo, hidden=(16, 16), warmup_steps=0).resolved()
    agents = [
        make_agent(config, build_policy(config), np.random.default_rng(seed)) for seed in (0, 1)
    ]
    rows, feature_dim = 8, agents[0].policy.encoder.feature_dim
    generator = torch.Generator().manual_seed(0)
    features = torch.randn(rows, feature_dim, generator=generator)
    batch = Batch(
        features, torch.rand(rows, 1) * 2 - 1, torch.randn(rows, 1), features, torch.zeros(rows, 1)
    )
    for step in range(2):
        agents[0].update(batch, step)
    agents[1].load_state_dict(agents[0].state_dict())

    def moments(agent: Agent) -> list[torch.Tensor]:
        optimisers = [p for p in agent.parts.values() if isinstance(p, torch.optim.Optimizer)]
        return [
            value.clone()
            for optimiser in optimisers
            for state in optimiser.state.values()
            for value in state.values()
            if isinstance(value, torch.Tensor)
        ]

    before = moments(agents[0])
    for step in range(2, 4):
        agents[1].update(batch, step)
    assert any(not torch.equal(a, b) for a, b in zip(before, moments(agents[1]), strict=True))
    assert all(torch.equal(a, b) for a, b in zip(before, moments(agents[0]), strict=True))


@pytest.mark.parametrize(("algo", "old_names"), [("sac", ["qf1", "qf2"]), ("ddpg", ["qf"])])
def test_a_checkpoint_with_the_old_critic_names_gets_a_clear_error(
    algo: str, old_names: list[str]
) -> None:
    """SAC's and DDPG's critics were ``qf*`` before they were ``critic*`` as in TD3."""
    from robotkit.train.loop import make_agent

    config = TrainConfig(algo=algo, hidden=(16, 16)).resolved()
    agent = make_agent(config, build_policy(config), np.random.default_rng(0))
    state = agent.state_dict()
    renamed = {
        k.replace("critic", "qf") if "optimizer" not in k else k: v for k, v in state.items()
    }
    assert set(old_names) <= set(renamed)
    with pytest.raises(ValueError, match=r"lacks critic.*an earlier robotkit's layout"):
        agent.load_state_dict(renamed)
    agent.load_state_dict(state)  # the current layout loads
