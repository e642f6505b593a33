"""Exploration noise of the deterministic-policy agents (TD3, DDPG): white, pink or OU.

TD3 explores with Gaussian noise that is white from step to step. On the pendulum the
MCU's exponential filter (α 0.5) and the servo's lag low-pass every action, so white
noise of std 0.1 reaches the arm as about 0.06 and a swing-up, which needs slow pumping
over tens of steps, gets little of its power. Coloured noise keeps its low frequencies:
pink noise (power ∝ 1/f; Eberhard et al., "Pink noise is all you need", ICLR 2023, found
it the best default across continuous-control tasks) and Ornstein-Uhlenbeck noise
(DDPG's, power ∝ 1/f² above its corner). Every kind has the same per-step standard
deviation (``std``), so only where its power lies differs.

A noise process draws from the agent's generator; ``reset`` at each episode's start.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

EXPLORATION_NOISES = ("gaussian", "pink", "ou")
"""``gaussian``: white, N(0, std²) each step (Fujimoto's TD3); ``pink``: 1/f power, one
sequence per episode; ``ou``: Ornstein-Uhlenbeck with :data:`OU_THETA`."""

OU_THETA = 0.15
"""Mean reversion per step of the OU process (Lillicrap et al.'s DDPG: θ 0.15)."""


class NoiseProcess(Protocol):
    """One step's exploration noise, [action_dim] float32."""

    def reset(self) -> None:
        """A new episode starts."""

    def sample(self) -> np.ndarray: ...


class WhiteNoise:
    """N(0, std²) independently each step."""

    def __init__(self, std: float, action_dim: int, rng: np.random.Generator) -> None:
        self.std, self.action_dim, self.rng = std, action_dim, rng

    def reset(self) -> None:
        pass

    def sample(self) -> np.ndarray:
        noise: np.ndarray = self.rng.normal(0.0, self.std, size=self.action_dim)
        return noise.astype(np.float32)


def pink_sequence(
    length: int, dims: int, rng: np.random.Generator, beta: float = 1.0
) -> np.ndarray:
    """``dims`` Gaussian sequences of ``length`` steps with power ∝ 1/f^beta and unit
    variance, [length, dims]: spectral synthesis (random Gaussian Fourier coefficients
    shaped by f^(-beta/2), inverse FFT), the lowest frequency 1/length, scaled by the
    theoretical standard deviation of the shaped spectrum."""
    frequencies = np.fft.rfftfreq(length)
    frequencies[0] = 1.0 / length
    scales = frequencies ** (-beta / 2.0)
    # a real sequence: the DC term (and, for even lengths, the Nyquist term) have no
    # imaginary part, so their real part carries the whole of their power
    weights = scales[1:].copy()
    weights[-1] *= (1 + length % 2) / 2.0
    sigma = 2.0 * math.sqrt(float(np.sum(weights**2))) / length
    real = rng.normal(size=(dims, scales.size)) * scales
    imaginary = rng.normal(size=(dims, scales.size)) * scales
    imaginary[:, 0] = 0.0
    real[:, 0] *= math.sqrt(2.0)
    if length % 2 == 0:
        imaginary[:, -1] = 0.0
        real[:, -1] *= math.sqrt(2.0)
    sequences = np.fft.irfft(real + 1j * imaginary, n=length, axis=1) / sigma
    return np.ascontiguousarray(sequences.T)


class PinkNoise:
    """Pink noise: one 1/f sequence per episode (``episode_steps`` long; a longer episode
    continues with a fresh sequence), times ``std``."""

    def __init__(
        self, std: float, action_dim: int, rng: np.random.Generator, episode_steps: int
    ) -> None:
        if episode_steps < 2:
            raise ValueError(f"pink noise needs episodes of at least 2 steps, got {episode_steps}")
        self.std, self.action_dim, self.rng = std, action_dim, rng
        self.episode_steps = episode_steps
        self._sequence = np.zeros((0, action_dim), np.float32)
        self._index = 0

    def reset(self) -> None:
        self._index = len(self._sequence)  # the next sample draws a new sequence

    def sample(self) -> np.ndarray:
        if self._index >= len(self._sequence):
            unit = pink_sequence(self.episode_steps, self.action_dim, self.rng)
            self._sequence = (unit * self.std).astype(np.float32)
            self._index = 0
        noise = self._sequence[self._index]
        self._index += 1
        return noise


class OrnsteinUhlenbeckNoise:
    """x ← (1 − θ)·x + σ·ε, from 0 at each episode's start, σ chosen so that the
    stationary standard deviation is ``std``."""

    def __init__(
        self, std: float, action_dim: int, rng: np.random.Generator, theta: float = OU_THETA
    ) -> None:
        self.rng, self.theta = rng, theta
        self.sigma = std * math.sqrt(1.0 - (1.0 - theta) ** 2)
        self.state = np.zeros(action_dim)

    def reset(self) -> None:
        self.state = np.zeros_like(self.state)

    def sample(self) -> np.ndarray:
        shock = self.rng.normal(0.0, self.sigma, size=self.state.shape)
        self.state = (1.0 - self.theta) * self.state + shock
        return self.state.astype(np.float32)


def make_noise(
    kind: str, std: float, action_dim: int, rng: np.random.Generator, episode_steps: int
) -> NoiseProcess:
    """The noise process ``kind`` (:data:`EXPLORATION_NOISES`); a clear error otherwise."""
    if kind == "gaussian":
        return WhiteNoise(std, action_dim, rng)
    if kind == "pink":
        return PinkNoise(std, action_dim, rng, episode_steps)
    if kind == "ou":
        return OrnsteinUhlenbeckNoise(std, action_dim, rng)
    raise ValueError(
        f"unknown exploration noise {kind!r}; choose one of: {', '.join(EXPLORATION_NOISES)}"
    )
