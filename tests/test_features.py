"""What actor and critic see: observation normalisation and the GRU's input scale."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from robotkit.agents.encoder import GRUEncoder, GRUSpec
from robotkit.agents.policy import build_policy, observation_normalisation
from robotkit.robots import get_robot
from robotkit.train.config import TrainConfig


def test_typical_maps_the_pendulums_operating_ranges_to_unit_scale() -> None:
    pendulum = get_robot("pendulum")
    _, bounds = observation_normalisation(pendulum, "bounds")
    mean, typical = observation_normalisation(pendulum, "typical")
    velocity, arm_velocity = (
        pendulum.field_index("pendulum_velocity"),
        pendulum.field_index("arm_velocity"),
    )
    # the spin limit (2 rev/s) and the arm's speed, not the sensors' ±10 and ±20
    assert typical[velocity] == 2.0 and bounds[velocity] == 10.0
    assert typical[arm_velocity] == 5.0 and bounds[arm_velocity] == 20.0
    others = [i for i in range(pendulum.observation_dim) if i not in (velocity, arm_velocity)]
    np.testing.assert_array_equal(typical[others], bounds[others])
    np.testing.assert_array_equal(mean, np.zeros(pendulum.observation_dim))


def test_typical_falls_back_to_the_bounds_where_a_spec_gives_none() -> None:
    quadruped = get_robot("quadruped")
    np.testing.assert_array_equal(
        observation_normalisation(quadruped, "typical")[1],
        observation_normalisation(quadruped, "bounds")[1],
    )
    with pytest.raises(ValueError, match="unknown observation normalisation 'max'"):
        observation_normalisation(quadruped, "max")


def test_input_scale_multiplies_the_input_weights_only() -> None:
    plain = GRUEncoder(GRUSpec(input_dim=6, hidden=16, layers=2))
    scaled = GRUEncoder(GRUSpec(input_dim=6, hidden=16, layers=2, input_scale=3.0))
    for (name, a), (_, b) in zip(
        plain.gru.named_parameters(), scaled.gru.named_parameters(), strict=True
    ):
        factor = 3.0 if name.startswith("weight_ih") else 1.0
        torch.testing.assert_close(b, a * factor)
    assert plain.content_hash() != scaled.content_hash()


def test_an_artefact_from_before_input_scale_keeps_its_hash(tmp_path: Path) -> None:
    encoder = GRUEncoder(GRUSpec(input_dim=6, hidden=8, layers=1))
    encoder.save(tmp_path)
    card = json.loads((tmp_path / "encoder.json").read_text())
    del card["spec"]["input_scale"]  # what format 1 wrote before the field existed
    old = hashlib.sha256(json.dumps(card["spec"], sort_keys=True).encode())
    weights = encoder.weight_arrays()
    for name in sorted(weights):
        old.update(name.encode())
        old.update(str(weights[name].shape).encode())
        old.update(np.ascontiguousarray(weights[name], dtype="<f4").tobytes())
    card["sha256"] = "sha256:" + old.hexdigest()
    (tmp_path / "encoder.json").write_text(json.dumps(card))
    loaded = GRUEncoder.load(tmp_path)
    assert loaded.spec == encoder.spec and asdict(loaded.spec)["input_scale"] == 1.0


def test_bad_scales_are_refused() -> None:
    with pytest.raises(ValueError, match="encoder-input-scale and recurrent-scale must be"):
        TrainConfig(encoder_input_scale=0.0).resolved()


@pytest.mark.parametrize("algo", ["r-td3", "stack-td3", "sac", "ddpg", "td3"])
def test_per_group_init_gives_history_and_current_inputs_their_own_fan_in(algo: str) -> None:
    from robotkit.agents.networks import first_linear
    from robotkit.train.loop import make_agent

    config = TrainConfig(algo=algo, feature_init="per-group").resolved()
    torch.manual_seed(0)
    policy = build_policy(config)
    agent = make_agent(config, policy, np.random.default_rng(0))
    history = policy.encoder.history_columns()
    feature_dim = policy.encoder.feature_dim
    current = [i for i in range(feature_dim) if not history.start <= i < history.stop]
    count = history.stop - history.start
    actor = first_linear(policy.actor).weight.detach()
    online = agent.critic if hasattr(agent, "critic") else agent.critic1  # type: ignore[attr-defined]
    critic = (
        online.weights[0].detach()[0].T  # TD3's stacked twin critic
        if hasattr(online, "weights")
        else first_linear(online).weight.detach()
    )
    # uniform in ±bound: the largest of 256 × n draws sits just below the bound
    assert actor[:, current].abs().max() == pytest.approx(len(current) ** -0.5, rel=0.02)
    assert critic[:, current].abs().max() == pytest.approx((len(current) + 1) ** -0.5, rel=0.02)
    if count:
        assert actor[:, history].abs().max() == pytest.approx(count**-0.5, rel=0.02)
    else:  # plain TD3 has no history: per-group is PyTorch's init
        assert actor.abs().max() == pytest.approx(feature_dim**-0.5, rel=0.02)


def test_fan_in_init_is_pytorchs_over_all_inputs() -> None:
    from robotkit.agents.networks import first_linear

    torch.manual_seed(0)
    config = TrainConfig(algo="r-td3", feature_init="fan-in").resolved()
    actor = first_linear(build_policy(config).actor).weight.detach()
    assert actor[:, :6].abs().max() == pytest.approx(134**-0.5, rel=0.02)
    with pytest.raises(ValueError, match="feature-init must be one of fan-in, per-group"):
        TrainConfig(feature_init="xavier").resolved()


def test_defaults_per_robot_and_what_an_older_run_recorded() -> None:
    pendulum = TrainConfig(robot="pendulum", algo="r-td3").resolved()
    assert (pendulum.observation_norm, pendulum.feature_init, pendulum.grad_clip) == (
        "typical",
        "per-group",
        0.0,
    )
    quadruped = TrainConfig(robot="quadruped", algo="r-td3").resolved()
    assert (quadruped.observation_norm, quadruped.feature_init, quadruped.grad_clip) == (
        "bounds",
        "fan-in",
        0.1,
    )
    r_dqn = TrainConfig(robot="pendulum", algo="r-dqn").resolved()  # measured in issue #26
    assert (r_dqn.observation_norm, r_dqn.feature_init, r_dqn.grad_clip) == (
        "typical",
        "per-group",
        0.0,
    )
    assert (r_dqn.update_every, r_dqn.seed_replay) == (1, "none")  # planner seeds TD3 only
    sac = TrainConfig(robot="pendulum", algo="sac").resolved()  # not measured: general
    assert (sac.observation_norm, sac.feature_init, sac.seed_replay) == ("bounds", "fan-in", "none")
    explicit = TrainConfig(robot="pendulum", algo="r-td3", grad_clip=0.1).resolved()
    assert explicit.grad_clip == 0.1
    stored = json.loads(pendulum.to_json())
    del stored["feature_init"]  # a config.json written before the field existed
    assert TrainConfig.from_json(json.dumps(stored)).feature_init == "fan-in"
    with pytest.raises(ValueError, match="needs a resolved config"):
        build_policy(TrainConfig())
