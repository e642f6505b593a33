"""Domain randomisation: a new servo, pendulum and link every episode, drawn from a seed.

``twin://randomized`` is the default twin with each robot's ranges around it
(``sim_models/pendulum/README.md`` gives them and their sources); a realism file's
``[randomize]`` table sets ranges of its own, around what the file says (for example what
``robotkit identify`` fitted to your robot). Each episode's draws are in
``info["randomized"]``, so a run can be analysed by them.
"""

import math
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np

import robotkit  # noqa: F401  (registers the env ids)


def pump(observation: np.ndarray) -> np.ndarray:
    """Energy pumping: move the arm with the swing, signed by which half it is in (ω·cos θ)."""
    return np.array([np.sign(observation[2] * observation[0])], dtype=np.float32)


def run(device: str, episodes: int = 3, seed: int = 0) -> None:
    env = gym.make("robotkit/Pendulum-v0", device=device)
    for episode in range(episodes):
        # seed the first reset only: the episodes after it draw anew, reproducibly
        observation, info = env.reset(seed=seed if episode == 0 else None)
        draws = info["randomized"]
        episode_return = 0.0
        for _ in range(500):
            observation, reward, terminated, truncated, info = env.step(pump(observation))
            episode_return += float(reward)
            if terminated or truncated:
                break
        shown = ", ".join(
            f"{key} {draws[key]:.2f}" for key in ("servo_torque", "pendulum_length", "tip_mass")
        )
        print(f"  episode {episode}: return {episode_return:8.1f}  ({shown})")
    env.close()


print("twin://randomized")
run("twin://randomized")

# one unit's fitted twin (a weak servo), randomised more narrowly around it
unit = Path(tempfile.mkdtemp()) / "my-robot.toml"
unit.write_text(
    'robot = "pendulum"\nbase = "randomized"\n\n'
    "[realism]\nservo_torque = [0.85]\n\n"
    "[randomize]\nservo_torque = [0.9, 1.05]\npendulum_length = [0.97, 1.03]\n"
)
print(f"twin://{unit}")
run(f"twin://{unit}")

quadruped = gym.make("robotkit/Quadruped-v0", device="twin://randomized")
_, info = quadruped.reset(seed=0)
draws = info["randomized"]
torso, friction, bias = (
    draws[key] for key in ("link_mass.torso", "foot_friction", "imu_pitch_bias_rad")
)
print(f"quadruped: {len(draws)} draws, e.g. torso mass x{torso:.3f}, foot friction")
print(f"  x{friction:.2f}, IMU pitch bias {bias:+.3f} rad")
quadruped.close()

# a run on the randomised twin keeps each training episode's draws in RUN/draws.csv, beside
# metrics.csv, so its returns can be read against them (needs the train extra: torch)
from robotkit.train import TrainConfig, train  # noqa: E402
from robotkit.train.rundir import RunDir  # noqa: E402

run_dir = Path(tempfile.mkdtemp()) / "run"
config = TrainConfig(algo="td3", steps=1_500, warmup_steps=500, device="twin://randomized")
train(config, run_dir)
run_folder = RunDir.open(run_dir)
episodes = [row for row in run_folder.read_metrics() if not math.isnan(row["episode_return"])]
returns = {row["episode"]: row["episode_return"] for row in episodes}  # not evaluations
for row in run_folder.read_draws():
    print(
        f"  training episode {row['episode']:.0f}: return {returns[row['episode']]:8.1f}, "
        f"servo torque x{row['servo_torque']:.2f}, latency x{row['action_latency_s']:.2f}"
    )
