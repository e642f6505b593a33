"""The replay buffer stores every feature row once and rebuilds next features from rows."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from robotkit.train.replay import ReplayBuffer  # noqa: E402


def fill(buffer: ReplayBuffer, episodes: list[int], start: float = 0.0) -> list[tuple]:
    """Episodes of the given lengths; feature of step t of episode e = [value, value];
    returns the transitions (feature, action, reward, terminated, next_feature)."""
    transitions = []
    value = start
    for episode, length in enumerate(episodes):
        feature = np.full(2, value, np.float32)
        buffer.start_episode(feature)
        for t in range(length):
            value += 1.0
            next_feature = np.full(2, value, np.float32)
            terminated = episode % 2 == 1 and t == length - 1
            action = np.array([value / 100], np.float32)
            buffer.add(action, -value, terminated, next_feature, t == length - 1)
            transitions.append((feature[0], action[0], -value, terminated, next_feature[0]))
            feature = next_feature
        value += 1000.0  # a new episode starts elsewhere
    return transitions


def as_set(batch) -> set[tuple]:
    return {
        (float(f[0]), round(float(a[0]), 5), float(r[0]), bool(d[0]), float(n[0]))
        for f, a, r, n, d in zip(*batch, strict=True)
    }


def test_sampled_transitions_are_exactly_the_stored_ones() -> None:
    buffer = ReplayBuffer(100, feature_dim=2, action_dim=1)
    transitions = fill(buffer, [5, 3, 7])
    assert len(buffer) == 15 == buffer.transitions
    # one row per step plus one observation-only row per finished episode
    assert buffer.size == 15 + 3
    expected = {(f, round(float(a), 5), r, d, n) for f, a, r, d, n in transitions}
    batch = buffer.sample(2000, np.random.default_rng(0))
    assert as_set(batch) == expected


def test_the_pending_row_is_never_sampled() -> None:
    buffer = ReplayBuffer(50, feature_dim=2, action_dim=1)
    buffer.start_episode(np.zeros(2, np.float32))
    buffer.add(np.zeros(1, np.float32), 0.0, False, np.ones(2, np.float32), False)
    batch = buffer.sample(100, np.random.default_rng(1))
    assert set(batch.features[:, 0].tolist()) == {0.0}
    assert set(batch.next_features[:, 0].tolist()) == {1.0}


def test_a_batch_holds_copies_that_later_writes_leave_alone() -> None:
    # an update (or the learner thread) may still read a batch while the loop adds rows
    buffer = ReplayBuffer(8, feature_dim=2, action_dim=1)
    fill(buffer, [6])
    batch = buffer.sample(64, np.random.default_rng(4))
    before = [tensor.clone() for tensor in batch]
    fill(buffer, [9], start=50.0)  # overwrites every row of the ring
    for kept, tensor in zip(before, batch, strict=True):
        assert torch.equal(kept, tensor)
    assert all(tensor.dtype == torch.float32 and tensor.is_contiguous() for tensor in batch)


def test_wrapping_keeps_next_features_right() -> None:
    buffer = ReplayBuffer(16, feature_dim=2, action_dim=1)
    transitions = fill(buffer, [6, 4, 9, 5, 7])
    batch = buffer.sample(4000, np.random.default_rng(2))
    everything = {(f, round(float(a), 5), r, d, n) for f, a, r, d, n in transitions}
    sampled = as_set(batch)
    assert sampled <= everything
    # the newest transitions survive the wrap
    assert (
        transitions[-1][0],
        round(float(transitions[-1][1]), 5),
        *transitions[-1][2:],
    ) in sampled
    assert len(buffer) <= 15


def test_save_and_load_round_trip(tmp_path) -> None:
    buffer = ReplayBuffer(40, feature_dim=2, action_dim=1)
    fill(buffer, [10, 12, 30])
    buffer.save(tmp_path)
    restored = ReplayBuffer(40, feature_dim=2, action_dim=1)
    restored.load(tmp_path)
    for name in ("features", "actions", "rewards", "terminated", "valid"):
        np.testing.assert_array_equal(getattr(restored, name), getattr(buffer, name))
    assert (restored.position, restored.size, restored.transitions) == (
        buffer.position,
        buffer.size,
        buffer.transitions,
    )
    with pytest.raises(ValueError, match="wide features"):
        ReplayBuffer(40, feature_dim=3, action_dim=1).load(tmp_path)


def test_extend_from_another_replay(tmp_path) -> None:
    source = ReplayBuffer(30, feature_dim=2, action_dim=1)
    transitions = fill(source, [5, 8, 12, 9])  # wraps
    source.save(tmp_path)
    target = ReplayBuffer(100, feature_dim=2, action_dim=1)
    added = target.extend_from(tmp_path)
    assert added == len(source)
    assert len(target) == added
    assert as_set(target.sample(3000, np.random.default_rng(3))) == as_set(
        source.sample(3000, np.random.default_rng(3))
    )
    everything = {(f, round(float(a), 5), r, d, n) for f, a, r, d, n in transitions}
    assert as_set(target.sample(3000, np.random.default_rng(4))) <= everything


def test_discrete_actions_come_back_as_indices() -> None:
    buffer = ReplayBuffer(20, feature_dim=2, action_dim=5, discrete=True)
    buffer.start_episode(np.zeros(2, np.float32))
    buffer.add(3, 1.0, False, np.ones(2, np.float32), True)
    batch = buffer.sample(4, np.random.default_rng(0))
    assert batch.actions.dtype == torch.int64
    assert batch.actions.shape == (4, 1)
    assert batch.actions.flatten().tolist() == [3, 3, 3, 3]


def test_a_million_pendulum_transitions_fit_in_600_mb() -> None:
    # np.zeros reserves pages lazily: this allocates address space, not memory
    buffer = ReplayBuffer(1_000_000, feature_dim=6 + 128, action_dim=1)
    megabytes = buffer.nbytes / 1e6
    print(f"1M pendulum transitions, 6 + 128 floats per feature: {megabytes:.0f} MB")
    assert megabytes <= 600


def n_step_reference(
    transitions: list[tuple], episodes: list[int], n: int, gamma: float
) -> dict[float, tuple[float, float, float]]:
    """From the stored list, per first feature: the discounted reward sum over up to ``n``
    steps of its episode (to a termination), 1 − γ^(k−1)·(1 − terminated), the k-th next
    feature."""
    reference, start = {}, 0
    for length in episodes:
        episode = transitions[start : start + length]
        start += length
        for i, (feature, *_rest) in enumerate(episode):
            total, steps, terminated, last_next = 0.0, 0, False, 0.0
            for j in range(i, min(i + n, length)):
                _, _, reward, terminated, last_next = episode[j]
                total += gamma ** (j - i) * reward
                steps += 1
                if terminated:
                    break
            bootstrap = 0.0 if terminated else gamma ** (steps - 1)
            reference[feature] = (total, 1.0 - bootstrap, last_next)
    return reference


@pytest.mark.parametrize(
    ("capacity", "episodes"), [(100, [5, 3, 7, 2]), (16, [6, 4, 9, 5, 7])]
)  # fmt: skip
def test_n_step_targets_sum_each_episodes_rewards_and_stop_at_its_end(
    capacity: int, episodes: list[int]
) -> None:
    """Odd episodes end terminated (no bootstrap), even ones by the time limit (bootstrap
    from the last next feature at γ^k); a ring that wrapped gives the same spans."""
    gamma = 0.9
    buffer = ReplayBuffer(capacity, feature_dim=2, action_dim=1, n_step=3, gamma=gamma)
    reference = n_step_reference(fill(buffer, episodes), episodes, 3, gamma)
    batch = buffer.sample(3000, np.random.default_rng(5))
    seen = set()
    for feature, reward, done, next_feature in zip(
        batch.features[:, 0].tolist(), batch.rewards[:, 0].tolist(),
        batch.dones[:, 0].tolist(), batch.next_features[:, 0].tolist(), strict=True,
    ):  # fmt: skip
        total, expected_done, expected_next = reference[feature]
        assert reward == pytest.approx(total, rel=1e-5), feature
        assert done == pytest.approx(expected_done, abs=1e-6), feature
        assert next_feature == expected_next, feature
        seen.add(feature)
    assert len(seen) == len(buffer)  # every sampleable row came up
    # a span that met the time limit bootstraps at a lower discount; one that terminated not
    assert {round(value, 4) for value in batch.dones[:, 0].tolist()} == {0.0, 0.1, 0.19, 1.0}


def test_one_step_replay_is_the_plain_sample() -> None:
    plain, one = ReplayBuffer(50, 2, 1), ReplayBuffer(50, 2, 1, n_step=1, gamma=0.5)
    fill(plain, [5, 3, 7])
    fill(one, [5, 3, 7])
    for a, b in zip(
        plain.sample(64, np.random.default_rng(3)), one.sample(64, np.random.default_rng(3)),
        strict=True,
    ):  # fmt: skip
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="n_step must be at least 1"):
        ReplayBuffer(10, 2, 1, n_step=0)
