"""Drive the pendulum twin over a serial line, as a USB-connected board would be driven.

Opens a pseudo-terminal, serves the twin on its master side (COBS frames, CRC-16), and runs
the Gymnasium env on the slave path with ``device="serial://<path>"``. Nothing to install
or start: the pty closes with the script. With a board, use ``serial:///dev/ttyACM0``.

    python examples/sim_device_serial.py
"""

import gymnasium as gym
import numpy as np

import robotkit  # noqa: F401  (registers robotkit/Pendulum-v0)
from robotkit.devices.server import ServerThread, open_server

server, path = open_server("pendulum", serial_path="pty")  # real time, streaming every 25 ms
with ServerThread(server):
    env = gym.make("robotkit/Pendulum-v0", device=f"serial://{path}")
    try:
        observation, info = env.reset(seed=0)
        episode_return = 0.0
        for _ in range(50):  # 3 s at the pendulum's 60 ms control period
            action = np.array([np.sign(observation[2] * observation[0])], dtype=np.float32)
            observation, reward, terminated, truncated, info = env.step(action)
            episode_return += float(reward)
        print(
            f"served on {path}: return {episode_return:.1f} over 50 steps, last ack latency "
            f"{info['latency_ms']:.1f} ms, missed deadlines {int(info['missed_deadlines_total'])}"
        )
    finally:
        env.close()
print(f"device: {server.stats.summary()}")
