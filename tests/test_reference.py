"""TD3's fast path against its autograd reference: whole updates, from the same state."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from _td3_layout import from_td3  # noqa: E402

from robotkit.agents.exploration import make_noise  # noqa: E402
from robotkit.agents.fast.adam import AdamSettings  # noqa: E402
from robotkit.agents.fast.layout import stacked_to_linear  # noqa: E402
from robotkit.agents.fast.td3 import TD3  # noqa: E402
from robotkit.agents.policy import build_policy  # noqa: E402
from robotkit.agents.td3 import ReferenceTD3  # noqa: E402
from robotkit.train.config import TrainConfig  # noqa: E402
from robotkit.train.loop import make_agent  # noqa: E402
from robotkit.train.replay import Batch  # noqa: E402

ROWS = 64
LR = 3e-4


def fast_agent(algo: str, adam_eps: float = 1e-8, **changes: object) -> Any:
    """The agent of ``algo``, in float32 and eager unless ``changes`` say otherwise (on a CPU
    with native bfloat16 the defaults would be bfloat16 and compiled)."""
    changes = {"matmul_precision": "float32", "compile_update": False, **changes}
    config = TrainConfig(algo=algo, hidden=(64, 64), **changes).resolved()  # type: ignore[arg-type]
    torch.manual_seed(0)
    agent = make_agent(config, build_policy(config), np.random.default_rng(0))
    if not config.fast_path:
        return agent
    assert isinstance(agent, TD3)
    if adam_eps != 1e-8:
        for optimizer in (agent.actor_optimizer, agent.critic_optimizer):
            optimizer.param_groups[0]["eps"] = adam_eps
        clip = config.grad_clip or 0.0
        agent.steps = dataclasses.replace(
            agent.steps,
            actor_adam=AdamSettings.of(agent.actor_optimizer, clip),
            critic_adam=AdamSettings.of(agent.critic_optimizer, clip),
        )
        agent._critic_step = agent.steps.critic_step
        agent._both_steps = agent.steps.critic_and_actor_step
    return agent


def batch_of(feature_dim: int, seed: int) -> Batch:
    generator = torch.Generator().manual_seed(seed)
    return Batch(
        features=torch.randn(ROWS, feature_dim, generator=generator),
        actions=torch.rand(ROWS, 1, generator=generator) * 2 - 1,
        # Q values of hundreds, as on the pendulum: the 0.1 clip then acts on every step
        rewards=torch.randn(ROWS, 1, generator=generator) * 10 - 5,
        next_features=torch.randn(ROWS, feature_dim, generator=generator),
        dones=(torch.rand(ROWS, 1, generator=generator) < 0.1).float(),
    )


def run_both(agent: TD3, reference: ReferenceTD3, seeds: range) -> list[tuple[float, float]]:
    """The same batches and target-smoothing noise through both; (fast, reference) critic
    losses per update."""
    losses = []
    feature_dim = agent.policy.encoder.feature_dim
    for seed in seeds:
        batch = batch_of(feature_dim, seed)
        torch.manual_seed(seed)  # TD3.update draws its noise with randn_like
        agent.update(batch, seed)
        torch.manual_seed(seed)
        noise = torch.randn_like(batch.actions)
        critic_loss, _ = reference.update(*batch, noise=noise)
        fast_loss = agent.pop_losses()["critic_loss"]
        losses.append((fast_loss, critic_loss))
    return losses


def assert_same_state(
    agent: Any,
    reference: ReferenceTD3,
    rtol: float,
    atol: float,
    moment_tolerance: tuple[float, float] | None = None,
) -> None:
    """Every parameter of both (and the first critic layer's Adam second moments, to
    ``moment_tolerance`` (rtol, atol), by default (rtol, atol/1000))."""
    for mine, theirs in zip(agent.actor.parameters(), reference.actor.parameters(), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=rtol, atol=atol)
    for mine, theirs in zip(
        agent.target_actor.parameters(), reference.target_actor.parameters(), strict=True
    ):
        torch.testing.assert_close(mine, theirs, rtol=rtol, atol=atol)
    pairs = (
        (agent.critic.layers, (reference.critic1, reference.critic2)),
        (agent.target_critic.layers, (reference.target_critic1, reference.target_critic2)),
    )
    for stacked, critics in pairs:
        for index, critic in enumerate(critics):
            linears = [layer for layer in critic if isinstance(layer, torch.nn.Linear)]
            for (weight, bias), linear in zip(stacked, linears, strict=True):
                mine_weight, mine_bias = stacked_to_linear(weight.detach(), bias.detach(), index)
                torch.testing.assert_close(
                    mine_weight, linear.weight.detach(), rtol=rtol, atol=atol
                )
                torch.testing.assert_close(mine_bias, linear.bias.detach(), rtol=rtol, atol=atol)
    state = agent.critic_optimizer.state[agent.critic.layers[0][0]]
    reference_state = reference.critic_optimizer.state[next(reference.critic1.parameters())]
    moment_rtol, moment_atol = moment_tolerance or (rtol, atol * 1e-3)
    torch.testing.assert_close(
        state["exp_avg_sq"][0].T, reference_state["exp_avg_sq"], rtol=moment_rtol, atol=moment_atol
    )


@pytest.mark.parametrize(
    ("algo", "grad_clip"),
    [("td3", 0.0), ("td3", 0.1), ("r-td3", 0.1), ("stack-td3", 0.0)],
)
def test_reference_and_fast_td3_agree_over_whole_updates(algo: str, grad_clip: float) -> None:
    # Adam's step is lr·m/(√v + ε): with torch's ε = 1e-8 a gradient at float32 rounding
    # level (a unit dead for the whole batch) still takes a step of up to lr, in a direction
    # the summation order decides. ε = 1e-3 here, in both, keeps Adam from amplifying
    # rounding, so that what is compared is the update rule; the test below uses 1e-8.
    agent = fast_agent(algo, adam_eps=1e-3, grad_clip=grad_clip, observation_norm="typical")
    for seed in range(4):  # a warm state: Adam moments, an odd update count
        torch.manual_seed(seed)
        agent.update(batch_of(agent.policy.encoder.feature_dim, 100 + seed), seed)
    agent.update(batch_of(agent.policy.encoder.feature_dim, 200), 4)
    agent.pop_losses()
    reference = from_td3(agent)
    assert reference.settings.adam_eps == 1e-3
    assert_same_state(agent, reference, rtol=0, atol=0)
    # 7 updates from an odd count: the actor and Polyak run on updates 6, 8 and 10 (delay 2)
    losses = run_both(agent, reference, range(7))
    assert reference.updates == agent.updates == 12
    assert_same_state(agent, reference, rtol=1e-5, atol=1e-6)
    for fast, slow in losses:
        assert fast == pytest.approx(slow, rel=1e-5)


def test_reference_and_fast_td3_agree_with_torchs_adam_epsilon() -> None:
    """With ε = 1e-8 rounding-level gradients may take steps of up to lr (see above): the
    parameters agree to 2·lr per step taken, and the losses to 1e-5."""
    agent = fast_agent("r-td3")
    reference = from_td3(agent)
    losses = run_both(agent, reference, range(6))
    assert_same_state(agent, reference, rtol=1e-5, atol=2 * LR * 6)
    for fast, slow in losses:
        assert fast == pytest.approx(slow, rel=1e-5)


def test_reference_catches_a_wrong_fast_path() -> None:
    """The comparison is sharp: a fast path with another smoothing clip drifts from it."""
    agent = fast_agent("td3", adam_eps=1e-3)
    reference = from_td3(agent)
    agent.steps = dataclasses.replace(agent.steps, noise_clip=0.4)
    agent._critic_step = agent.steps.critic_step
    agent._both_steps = agent.steps.critic_and_actor_step
    run_both(agent, reference, range(4))
    with pytest.raises(AssertionError):
        assert_same_state(agent, reference, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("compile_update", [False, True])
def test_reference_and_bfloat16_td3_agree_to_rounding(compile_update: bool) -> None:
    """bfloat16 products keep 8 bits of mantissa (relative rounding 2^-8 ≈ 0.4%); after
    six Adam steps of lr 3e-4 the parameters differ from float32's by a few lr-sized steps
    at most, far below the init's ±1/√fan_in: atol 3e-3 (10 lr steps), and losses 2%."""
    agent = fast_agent("r-td3", matmul_precision="bfloat16", compile_update=compile_update)
    reference = from_td3(agent)
    losses = run_both(agent, reference, range(6))
    # Adam's second moments are squared gradients, and a bfloat16 gradient element that sums
    # terms which cancel can be far off alone: compare the whole tensor instead. Measured:
    # 6.9% (r-td3, per-group init: the 134-wide first layer's weight gradient sums 64 rows
    # of bfloat16-rounded products), so within 15%
    assert_same_state(agent, reference, rtol=0.0, atol=3e-3, moment_tolerance=(1.0, 1.0))
    mine = agent.critic_optimizer.state[agent.critic.layers[0][0]]["exp_avg_sq"][0].T
    theirs = reference.critic_optimizer.state[next(reference.critic1.parameters())]["exp_avg_sq"]
    assert float((mine - theirs).norm() / theirs.norm()) < 0.15
    for fast, slow in losses:
        assert fast == pytest.approx(slow, rel=0.02)


@pytest.mark.parametrize("algo", ["td3", "r-td3"])
def test_reference_and_fast_td3_are_the_same_arithmetic_in_float64(algo: str) -> None:
    """In float64 rounding is out of the way: the hand-written gradients, the stacked
    critics and the fused Adam give the reference's numbers to 1e-12, through the policy
    delay, the clip and Polyak averaging, with torch's own ε."""
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        agent = fast_agent(algo, grad_clip=0.1)
        agent.tensors = agent._gather_tensors()
        reference = from_td3(agent)
        feature_dim = agent.policy.encoder.feature_dim
        for seed in range(6):
            batch = Batch(*(t.double() for t in batch_of(feature_dim, seed)))
            torch.manual_seed(seed)
            agent.update(batch, seed)
            torch.manual_seed(seed)
            reference.update(*batch, noise=torch.randn_like(batch.actions))
        assert agent.critic.layers[0][0].dtype == torch.float64
        assert_same_state(agent, reference, rtol=1e-12, atol=1e-12)
    finally:
        torch.set_default_dtype(previous)


def test_fast_path_off_trains_the_reference_from_the_same_weights() -> None:
    """``--fast-path off``: the same seed gives the reference agent the fast path's starting
    weights, and in float64 the two train identically (target smoothing noise and all)."""
    from robotkit.agents.td3 import ReferenceTD3Agent

    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        fast = fast_agent("r-td3")
        fast.tensors = fast._gather_tensors()
        slow = fast_agent("r-td3", fast_path=False)
        assert isinstance(slow, ReferenceTD3Agent)
        feature_dim = fast.policy.encoder.feature_dim
        for agent in (fast, slow):
            for seed in range(5):
                batch = Batch(*(t.double() for t in batch_of(feature_dim, seed)))
                torch.manual_seed(seed)
                agent.update(batch, seed)
        assert_same_state(fast, slow.reference, rtol=1e-12, atol=1e-12)
        assert slow.pop_losses()["critic_loss"] == pytest.approx(
            fast.pop_losses()["critic_loss"], rel=1e-12
        )
        feature = torch.zeros(1, feature_dim)
        # noise of std 0: explore is then the actor itself (the agent drew its noise at build)
        slow.exploration = make_noise("gaussian", 0.0, 1, np.random.default_rng(0), 500)
        np.testing.assert_allclose(
            slow.explore(feature, 0), fast.actor(feature)[0].detach().numpy(), atol=1e-12
        )
    finally:
        torch.set_default_dtype(previous)


def test_a_run_with_the_reference_trains_checkpoints_and_resumes(tmp_path: Path) -> None:
    from robotkit.train.loop import train
    from robotkit.train.rundir import RunDir

    config = TrainConfig(
        algo="r-td3", fast_path=False, steps=300, warmup_steps=100, batch_size=32,
        hidden=(32, 32), encoder_hidden=16, eval_interval=150, eval_episodes=1,
        checkpoint_interval=150, buffer_size=2_000,
    )  # fmt: skip
    first = train(config, tmp_path / "run")
    assert first.steps == 300
    assert RunDir.open(tmp_path / "run").config.fast_path is False
    again = train(dataclasses.replace(config, steps=450), tmp_path / "run", resume=True)
    assert again.steps == 450 and math.isfinite(again.last_eval_mean)
    with pytest.raises(ValueError, match="--fast-path off trains the float32 eager reference"):
        TrainConfig(algo="td3", fast_path=False, compile_update=True).resolved()
    with pytest.raises(ValueError, match="--fast-path off is implemented for the TD3 family"):
        TrainConfig(algo="sac", fast_path=False).resolved()
