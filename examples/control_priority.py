"""Train over a real-time link with the control loop at real-time priority (Linux).

Serves the pendulum twin in real time on a pseudo-terminal, as a USB-connected board, and
trains TD3 on it with ``control_priority=10`` (``robotkit train ... --control-priority
10``): the thread that steps the robot runs under ``SCHED_RR``, ahead of everything else on
a busy host, while the gradient updates run on an ordinary thread beside it. Prints the
intervals between actions as the board saw them (the period is 60 ms). Needs root or an
``rtprio`` limit (``ulimit -r``); without them it says so and stops.

    python examples/control_priority.py            # 600 steps: about 40 s of real time
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import robotkit  # noqa: F401 - registers the envs
from robotkit.devices.server import ServerThread, open_server
from robotkit.realtime import RealtimeError
from robotkit.train import TrainConfig, train

server, path = open_server("pendulum", serial_path="pty")  # real time, streaming every 25 ms
config = TrainConfig(
    algo="td3",
    device=f"serial://{path}",
    steps=600,
    warmup_steps=300,
    eval_interval=600,
    eval_episodes=1,
    learner="thread",
    control_priority=10,
)
with ServerThread(server), tempfile.TemporaryDirectory() as folder:
    try:
        result = train(config, Path(folder) / "run")
    except RealtimeError as refused:
        raise SystemExit(f"not run: {refused}") from None
print(f"{result.steps} steps in real time, the control loop under SCHED_RR 10")
print(f"the board saw: {server.stats.summary()}")
