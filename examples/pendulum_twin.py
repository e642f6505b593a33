"""Drive the pendulum twin from Python: a hand-written swing policy, then the ideal twin."""

import gymnasium as gym
import numpy as np

import robotkit  # noqa: F401  (registers robotkit/Pendulum-v0)
from robotkit.devices.twin import TwinRealism


def pump(observation: np.ndarray) -> np.ndarray:
    """Energy pumping: move the arm with the swing, signed by which half it is in (ω·cos θ)."""
    return np.array([np.sign(observation[2] * observation[0])], dtype=np.float32)


for label, options in [
    ("default twin", {}),
    ("ideal twin", {"device": "twin://ideal"}),
    ("slow WiFi", {"realism": TwinRealism(action_latency_s=0.04, action_jitter_s=0.02)}),
]:
    env = gym.make("robotkit/Pendulum-v0", **options)
    observation, info = env.reset(seed=0)
    episode_return, trips = 0.0, 0
    for _ in range(500):
        observation, reward, terminated, truncated, info = env.step(pump(observation))
        episode_return += float(reward)
        if terminated or truncated:
            break
    print(f"{label:12s} return {episode_return:8.1f}  safety trips {info['episode_safety_trips']}")
    env.close()
