"""Export a training run's policy to ONNX, then run it on the twin with onnxruntime only.

    python examples/export_and_run.py runs/pendulum-r-td3   # a run you trained
    python examples/export_and_run.py                       # trains a 2,000-step smoke run

The same as ``robotkit export RUN_DIR -o pendulum.onnx`` and ``robotkit run pendulum.onnx``.
The second half is what a robot's host runs: it needs numpy, gymnasium and onnxruntime,
never torch.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import gymnasium as gym

import robotkit  # noqa: F401 - registers the envs
from robotkit.envs import env_id_for
from robotkit.runtime import OnnxPolicy


def export(run_dir: Path, output: Path) -> None:
    """The training machine's half (torch): one ONNX file, checked against torch."""
    from robotkit.export import export_run

    result = export_run(run_dir, output)
    print(f"wrote {output} ({result.size_bytes / 1024:.0f} KiB), {result.info.algo} policy")
    print(f"onnxruntime vs torch over one twin episode: {result.parity.describe()}")


def smoke_run(directory: Path) -> Path:
    from robotkit.train import TrainConfig, train

    config = TrainConfig(steps=2_000, warmup_steps=1_000, eval_interval=2_000, eval_episodes=1)
    return train(config, directory / "pendulum-r-td3").run_dir


def main() -> None:
    with tempfile.TemporaryDirectory() as scratch:
        run_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else smoke_run(Path(scratch))
        path = Path(scratch) / "pendulum.onnx"
        export(run_dir, path)

        # the robot's half: no torch from here on
        policy = OnnxPolicy(path, robot="pendulum")
        env = gym.make(env_id_for(policy.info.robot, policy.info.discrete))  # device="mqtt://..."
        for episode in range(2):
            observation, _ = env.reset(seed=episode)
            policy.reset()  # zero the GRU state at every episode start
            episode_return, done = 0.0, False
            while not done:
                observation, reward, terminated, truncated, _ = env.step(policy.act(observation))
                episode_return += float(reward)
                done = terminated or truncated
            print(f"episode {episode}: return {episode_return:.1f}")
        env.close()


if __name__ == "__main__":
    main()
