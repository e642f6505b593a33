"""What each exploration noise does to the pendulum's servo: white, pink and OU.

    python examples/exploration_noise.py

Each kind draws 500 steps (one episode) at the same per-step std, 0.1, around a resting
policy (action 0); the MCU's exponential filter (alpha 0.5, as the board applies it)
turns each into the servo command. White noise loses about 40 % of its std in the filter
and changes sign every other step; pink and OU noise keep their slow swings, which is
what pumping a swing-up needs. Train with one: ``robotkit train pendulum --algo r-td3
--exploration-noise pink``.
"""

from __future__ import annotations

import numpy as np

from robotkit.agents.exploration import EXPLORATION_NOISES, make_noise
from robotkit.mcu.core import ExponentialFilter
from robotkit.mcu.pendulum import PendulumMcuConfig


def filtered(actions: np.ndarray) -> np.ndarray:
    """The servo commands the pendulum's MCU makes of ``actions`` (its own filter)."""
    action_filter = ExponentialFilter(PendulumMcuConfig().filter_alpha)
    return np.array([action_filter.update(float(action)) for action in actions])


def main() -> None:
    print(f"{'noise':9s} {'action std':>10s} {'command std':>11s} {'lag-1 corr':>10s}")
    for kind in EXPLORATION_NOISES:
        noise = make_noise(kind, 0.1, 1, np.random.default_rng(0), episode_steps=500)
        noise.reset()
        actions = np.clip([noise.sample()[0] for _ in range(500)], -1.0, 1.0)
        commands = filtered(actions)
        correlation = np.corrcoef(actions[:-1], actions[1:])[0, 1]
        print(f"{kind:9s} {actions.std():10.3f} {commands.std():11.3f} {correlation:10.2f}")


if __name__ == "__main__":
    main()
