"""One replay buffer for every algorithm, storing each feature row once.

A transition's next feature is, except at an episode's end, the feature of the next row,
so it is never stored twice. Rows are written in time order into a ring:

- ``start_episode(feature)`` writes the episode's first feature into a *pending* row;
- ``add(action, reward, terminated, next_feature, episode_end)`` completes the pending
  row with its action, reward and termination, marks it sampleable, and writes
  ``next_feature`` into the next row. That row is pending again, unless the episode ended:
  then it stays an *observation-only* row holding the final next feature, never sampled,
  and the next episode starts one row further.

Only rows whose successor is in the buffer are sampleable (``valid``), so the next row of a
sampled row is always its true next feature, also when the ring wraps.

With ``n_step`` > 1 a sampled transition spans up to ``n_step`` rows of its episode: the
reward is r_t + γ r_{t+1} + ... over the k rows it spans (k < n at a termination or the
episode's end), the next feature is the k-th successor's, and ``dones`` is
1 − γ^(k−1)·(1 − terminated), so every update's ``r + (1 − done)·γ·Q(s')`` is the n-step
target r + γ^k (1 − terminated) Q(s_{t+k}) with no change to the update rules. (Uncorrected
for the off-policy actions inside the span, as in D4PG and Rainbow.) One million
pendulum transitions with a 128-wide encoding: 1M x (6 + 128) float32 features plus
action, reward and two flags, about 546 MB (``ReplayBuffer.nbytes``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from robotkit.agents.batch import Batch

_ARRAYS = ("features", "actions", "rewards", "terminated", "valid")


class ReplayBuffer:
    """A ring of ``capacity`` feature rows (see the module docstring)."""

    def __init__(
        self,
        capacity: int,
        feature_dim: int,
        action_dim: int,
        discrete: bool = False,
        n_step: int = 1,
        gamma: float = 0.99,
    ) -> None:
        if capacity < 2:
            raise ValueError(f"replay capacity must be at least 2, got {capacity}")
        if n_step < 1:
            raise ValueError(f"n_step must be at least 1, got {n_step}")
        self.n_step = n_step
        self.gamma = gamma
        """The discount the n-step sums use (the update rule's own)."""
        self.capacity = capacity
        self.feature_dim = feature_dim
        self.action_dim = action_dim
        self.discrete = discrete
        self.features = np.zeros((capacity, feature_dim), np.float32)
        self.actions = np.zeros((capacity, 1 if discrete else action_dim), np.float32)
        self.rewards = np.zeros((capacity, 1), np.float32)
        self.terminated = np.zeros((capacity, 1), np.float32)
        self.valid = np.zeros(capacity, np.bool_)
        self.position = 0
        """Row of the pending (or next) row."""
        self.size = 0
        """Rows ever written, capped at capacity."""
        self.pending = False
        """Whether ``position`` holds a feature awaiting its transition."""
        self.transitions = 0
        """Transitions ever added (not capped)."""

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, name).nbytes for name in _ARRAYS)

    def __len__(self) -> int:
        """Sampleable transitions."""
        return int(np.count_nonzero(self.valid))

    def _write_row(self, feature: np.ndarray) -> None:
        self.features[self.position] = feature
        self.valid[self.position] = False
        self.size = max(self.size, self.position + 1)
        self.pending = True

    def _advance(self) -> None:
        self.position = (self.position + 1) % self.capacity

    def start_episode(self, feature: np.ndarray) -> None:
        """The first feature of an episode."""
        if self.pending:  # an unfinished episode (a resume, a timeout): leave its last row
            self._advance()
        self._write_row(feature)

    def add(
        self,
        action: np.ndarray | int,
        reward: float,
        terminated: bool,
        next_feature: np.ndarray,
        episode_end: bool,
    ) -> None:
        """Complete the pending row's transition and store its next feature."""
        if not self.pending:
            raise RuntimeError("call start_episode() before add()")
        row = self.position
        self.actions[row] = action
        self.rewards[row, 0] = reward
        self.terminated[row, 0] = float(terminated)
        self._advance()
        self._write_row(next_feature)
        self.valid[row] = True
        self.transitions += 1
        if episode_end:
            self._advance()
            self.pending = False

    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """Uniform indices of sampleable rows (rejection of the few invalid rows)."""
        high = self.size
        indices = rng.integers(0, high, size=batch_size)
        bad = ~self.valid[indices]
        while bad.any():
            indices[bad] = rng.integers(0, high, size=int(bad.sum()))
            bad = ~self.valid[indices]
        return indices

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """A uniform minibatch of transitions: fresh arrays (``numpy.take``, which gathers
        rows at about half the cost of torch's indexing) handed to torch without a copy."""
        rows = self.sample_indices(batch_size, rng)

        def gathered(array: np.ndarray, at: np.ndarray = rows) -> Tensor:
            return torch.from_numpy(array.take(at, axis=0))

        actions = gathered(self.actions)
        if self.n_step == 1:
            next_rows = rows + 1
            next_rows[next_rows == self.capacity] = 0
            rewards, dones = gathered(self.rewards), gathered(self.terminated)
        else:
            next_rows, reward_sums, bootstrap = self.n_step_spans(rows)
            rewards = torch.from_numpy(reward_sums[:, None])
            dones = torch.from_numpy(1.0 - bootstrap[:, None])
        return Batch(
            features=gathered(self.features),
            actions=actions.long() if self.discrete else actions,
            rewards=rewards,
            next_features=gathered(self.features, next_rows),
            dones=dones,
        )

    def n_step_spans(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each sampled row: the row of its bootstrap feature, the discounted reward sum
        over the rows it spans, and γ^(k−1)·(1 − terminated) (see the module docstring)."""
        last = rows.copy()
        reward_sums = self.rewards[rows, 0].astype(np.float64)
        terminated = self.terminated[rows, 0] > 0
        bootstrap = np.ones(len(rows))
        going = ~terminated
        for k in range(1, self.n_step):
            successor = (last + 1) % self.capacity
            # a successor that is itself a transition is the same episode's next step
            going &= self.valid[successor]
            if not going.any():
                break
            last[going] = successor[going]
            reward_sums[going] += self.gamma**k * self.rewards[successor[going], 0]
            bootstrap[going] *= self.gamma
            terminated[going] = self.terminated[successor[going], 0] > 0
            going &= ~terminated
        bootstrap[terminated] = 0.0
        next_rows = (last + 1) % self.capacity
        return next_rows, reward_sums.astype(np.float32), bootstrap.astype(np.float32)

    def transitions_of_rows(self) -> np.ndarray:
        """Indices of every sampleable row (for tests and seeding)."""
        return np.flatnonzero(self.valid)

    # -- persistence -----------------------------------------------------------------------

    def save(self, directory: Path) -> None:
        """Write the used rows and the ring's position as ``.npy`` files into ``directory``."""
        directory.mkdir(parents=True, exist_ok=True)
        for name in _ARRAYS:
            np.save(directory / f"{name}.npy", getattr(self, name)[: self.size])
        np.save(
            directory / "ring.npy",
            np.array(
                [self.capacity, self.position, self.size, int(self.pending), self.transitions],
                np.int64,
            ),
        )

    def load(self, directory: Path) -> None:
        """Restore what :meth:`save` wrote (same feature and action widths)."""
        capacity, position, size, pending, transitions = np.load(directory / "ring.npy")
        features = np.load(directory / "features.npy", mmap_mode="r")
        if features.shape[1] != self.feature_dim:
            raise ValueError(
                f"replay in {directory} has {features.shape[1]}-wide features, "
                f"this run needs {self.feature_dim}"
            )
        if capacity != self.capacity:
            raise ValueError(f"replay in {directory} has capacity {capacity}, not {self.capacity}")
        for name in _ARRAYS:
            getattr(self, name)[:size] = np.load(directory / f"{name}.npy")
        self.position, self.size = int(position), int(size)
        self.pending, self.transitions = bool(pending), int(transitions)

    def extend_from(self, other_dir: Path) -> int:
        """Append the complete episodes' transitions saved in ``other_dir`` (another run's
        replay, same feature width) in time order; return how many were added."""
        capacity, position, size, _, _ = np.load(other_dir / "ring.npy")
        arrays = {name: np.load(other_dir / f"{name}.npy") for name in _ARRAYS}
        if arrays["features"].shape[1] != self.feature_dim:
            raise ValueError(
                f"the replay in {other_dir} has {arrays['features'].shape[1]}-wide features, "
                f"this run needs {self.feature_dim}"
            )
        # oldest row first: after a wrap the ring starts at ``position``
        start = int(position) if size == capacity else 0
        order = (np.arange(int(size)) + start) % int(size)
        added = 0
        in_episode = False
        for row in order:
            nxt = (row + 1) % int(capacity)
            if arrays["valid"][row]:
                if not in_episode:
                    self.start_episode(arrays["features"][row])
                    in_episode = True
                next_valid = bool(arrays["valid"][nxt]) and nxt != start
                self.add(
                    arrays["actions"][row] if not self.discrete else int(arrays["actions"][row, 0]),
                    float(arrays["rewards"][row, 0]),
                    bool(arrays["terminated"][row, 0]),
                    arrays["features"][nxt],
                    episode_end=not next_valid,
                )
                added += 1
                in_episode = next_valid
            else:
                in_episode = False
        if self.pending:
            self._advance()
            self.pending = False
        return added
