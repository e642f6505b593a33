"""Drive the pendulum twin over MQTT exactly as a board would be driven.

Serves the twin as a device on a background thread, then runs one short episode of the
Gymnasium env against it through the broker, and prints what ``info`` reports about timing.
Needs a running broker (e.g. ``mosquitto -v`` on this machine; ``set_tcp_nodelay true``
in its config keeps QoS 1 round trips under a millisecond).

    python examples/sim_device_mqtt.py mqtt://127.0.0.1:1883/pendulum-01

A real board (or ``robotkit sim-device pendulum --mqtt URL`` in another terminal) works the
same way: drop the server part and keep the env.
"""

import sys

import gymnasium as gym
import numpy as np

import robotkit  # noqa: F401  (registers robotkit/Pendulum-v0)
from robotkit.devices.server import ServerThread, open_server

url = sys.argv[1] if len(sys.argv) > 1 else "mqtt://127.0.0.1:1883/pendulum-01"

server, where = open_server("pendulum", mqtt_url=url)  # real time, streaming every 25 ms
with ServerThread(server):
    env = gym.make("robotkit/Pendulum-v0", device=url)  # 60 ms control period, as on hardware
    try:
        observation, info = env.reset(seed=0)
        latencies, missed = [], 0
        for _ in range(50):  # 3 s
            action = np.array([np.sign(observation[2] * observation[0])], dtype=np.float32)
            observation, reward, terminated, truncated, info = env.step(action)
            latencies.append(info["latency_ms"])
            missed += int(info["missed_deadline"])
        print(
            f"served on {where}: 50 steps, ack latency p50 {np.median(latencies):.1f} ms, "
            f"max {max(latencies):.1f} ms, missed deadlines {missed}, "
            f"dropped frames {int(info['dropped_frames_total'])}"
        )
    finally:
        env.close()
print(f"device: {server.stats.summary()}")
