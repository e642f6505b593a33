"""The minibatch type every update rule takes (the replay buffer in ``robotkit.train``
makes them)."""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor


class Batch(NamedTuple):
    """A minibatch of transitions (float32 tensors; ``actions`` int64 for discrete)."""

    features: Tensor
    """[B, feature_dim] what actor and critic see at s."""
    actions: Tensor
    """[B, action_dim] (continuous, [-1, 1]) or [B, 1] action indices (discrete)."""
    rewards: Tensor
    """[B, 1]"""
    next_features: Tensor
    """[B, feature_dim] at s'."""
    dones: Tensor
    """[B, 1] 1.0 where s' is terminal (not for time-limit truncation). Read as a factor,
    ``r + (1 - done)·γ·Q(s')``: an n-step replay sets it to 1 − γ^(k−1)·(1 − terminated) for
    a k-step span (``robotkit.train.replay``)."""
