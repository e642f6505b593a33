"""Drive the quadruped twin with a hand-written trot and save a GIF of it.

A trot moves diagonal legs together: front-left with rear-right, front-right with rear-left.
Each hip swings on a sine and each knee lifts its foot for half of the cycle. The "trot"
below walks the default twin forward about 0.3 m/s; change the numbers and watch the
distance (this is the kind of gait R-TD3 has to discover on its own).

    python examples/quadruped_gait.py            # prints distance and return per gait
    python examples/quadruped_gait.py --gif trot.gif
"""

import argparse
import math
from typing import Any

import gymnasium as gym
import numpy as np

import robotkit  # noqa: F401  (registers robotkit/Quadruped-v0)
from robotkit.video import write_video

PHASE = {"front_left": 0.0, "rear_right": 0.0, "front_right": math.pi, "rear_left": math.pi}


def trot(step: int, period_steps: int, hip: float, knee: float, lead: float) -> np.ndarray:
    """The 8 actions (hip, knee per leg, in SERVO_NAMES order) of a trot at ``step``.

    The knee folds (lifting the foot) for half of each cycle; ``lead`` shifts that half
    against the hip's swing, which decides whether the feet push the body forward or back.
    """
    action = []
    for leg in ("front_left", "front_right", "rear_left", "rear_right"):
        phase = 2 * math.pi * step / period_steps + PHASE[leg]
        action.append(hip * math.sin(phase))  # + swings the leg forward
        action.append(-knee * max(0.0, math.cos(phase + lead)))  # - folds the knee
    return np.array(action, dtype=np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gif", help="write the trot to this GIF (every other step)")
    args = parser.parse_args()
    gaits = {
        "stand": (8, 0.0, 0.0, 0.0),
        "trot": (8, 0.6, 0.4, -math.pi / 2),  # 0.4 s cycle: lift the foot as it swings ahead
        "trot back": (8, 0.6, 0.4, math.pi / 2),  # lift it as it swings back instead
        "slow trot": (16, 0.9, 0.8, 0.0),
    }
    for name, (period, hip, knee, lead) in gaits.items():
        env = gym.make("robotkit/Quadruped-v0", render_mode="rgb_array" if args.gif else None)
        env.reset(seed=0)
        frames: list[np.ndarray] = []
        total, info = 0.0, dict[str, Any]()
        for step in range(500):
            _, reward, terminated, truncated, info = env.step(trot(step, period, hip, knee, lead))
            total += float(reward)
            if args.gif and name == "trot" and step % 2 == 0:
                frames.append(env.render())  # type: ignore[arg-type]
            if terminated or truncated:
                break
        print(
            f"{name:10s} distance {info['episode_distance_m']:+6.2f} m  return {total:8.1f}"
            f"  steps {step + 1}  {'fell' if terminated else ''}"
        )
        env.close()
        if frames:
            print("wrote", write_video(args.gif, frames, fps=10))


if __name__ == "__main__":
    main()
