"""Twin env speed: robotkit/Pendulum-v0 beside Gymnasium's InvertedPendulum-v5, one run.

Prints env steps/s of both (one core, fixed action, no rendering) and how one robotkit step
splits between MuJoCo physics and robotkit's own code (virtual MCU, sensors, env).
Target: at least 5,000 env steps/s, robotkit's own code under half of a step.

    python bench/env_speed.py [--steps 20000]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np

import robotkit  # noqa: F401  (registers the envs)


def steps_per_second(env: gym.Env, steps: int) -> float:  # type: ignore[type-arg]
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    env.reset(seed=0)
    started = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - started)


def physics_seconds_per_step(env: gym.Env, steps: int) -> float:  # type: ignore[type-arg]
    """Time spent inside MuJoCo's mj_step per env step, timed around each call it makes."""
    plant = env.unwrapped.device.plant  # type: ignore[attr-defined]
    model, data = plant.model, plant.data
    spent = [0.0]

    def timed_step(count: int) -> None:
        if count > 0:
            started = time.perf_counter()
            mujoco.mj_step(model, data, nstep=count)
            spent[0] += time.perf_counter() - started

    plant.step = timed_step
    steps_per_second(env, steps)
    return spent[0] / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    args = parser.parse_args()

    ours = gym.make("robotkit/Pendulum-v0")
    ours_rate = steps_per_second(ours, args.steps)
    ours.close()
    timed = gym.make("robotkit/Pendulum-v0")
    started = time.perf_counter()
    physics_s = physics_seconds_per_step(timed, args.steps)
    timed_step_s = (time.perf_counter() - started) / args.steps
    timed.close()

    reference = gym.make("InvertedPendulum-v5")
    reference_rate = steps_per_second(reference, args.steps)
    reference.close()

    # the split comes from one instrumented run; the rate from an uninstrumented one
    own_share = max(0.0, timed_step_s - physics_s) / timed_step_s
    step_s = 1.0 / ours_rate
    physics_s = step_s * (1.0 - own_share)
    print(f"{'env':28s} {'steps/s':>10s}")
    print(f"{'robotkit/Pendulum-v0':28s} {ours_rate:10.0f}")
    print(f"{'InvertedPendulum-v5':28s} {reference_rate:10.0f}")
    print(f"ratio robotkit / InvertedPendulum-v5: {ours_rate / reference_rate:.2f}")
    print(
        f"robotkit step {step_s * 1e6:.1f} µs = MuJoCo physics {physics_s * 1e6:.1f} µs "
        f"(12 substeps) + robotkit code {(step_s - physics_s) * 1e6:.1f} µs "
        f"({own_share:.0%} of the step)"
    )
    print(
        f"targets: >= 5000 steps/s [{'met' if ours_rate >= 5000 else 'MISSED'}], "
        f"robotkit code < 50% [{'met' if own_share < 0.5 else 'MISSED'}]"
    )


if __name__ == "__main__":
    main()
