"""Policy inference speed: the exported R-TD3 policy in onnxruntime against torch eager.

One process, one thread for both (``torch.set_num_threads(1)``; the runtime's session
options), the paper's R-TD3 (3x128 GRU without bias, 256-256 actor) on the pendulum's
6-entry observation, the state carried from step to step as on a robot. Observations are
replayed from one twin episode the exported policy drove. The implementations take turns
in rounds so that a noisy machine slows them alike; every step of every round counts in
the percentiles.

Rows: torch eager (the policy as trained, under ``inference_mode``, eager torch's fastest,
and under ``no_grad``); a plain ``torch.onnx.export`` of it run by ``session.run`` with fresh
feeds (the starting point); ``OnnxPolicy.act`` (robotkit.runtime, checks included) on the
default graph (one ONNX GRU node per layer), on the GRU written as MatMuls
(``export_policy(..., decompose_gru=True)``) and on the int8 file. Also each file's size and the
time to load it. Targets: OnnxPolicy p50 <= 40 µs, p99 <= 200 µs, >= 5x torch at p50.
A second table times the same calls inside a control loop, a twin step between two policy
steps: that is what a robot's host sees, with the weights no longer hot in the cache.

    python bench/inference.py [--steps 500] [--rounds 20]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnx
import torch

from robotkit.agents.policy import build_policy
from robotkit.export import export_policy, policy_graph
from robotkit.export.onnx_export import episode_observations
from robotkit.runtime import OnnxPolicy
from robotkit.train.config import TrainConfig

Step = Callable[[np.ndarray], object]


def torch_eager(policy: torch.nn.Module, mode: type = torch.inference_mode) -> Step:
    """The torch policy stepped as trained; ``inference_mode`` is eager torch's fastest."""
    state = list(policy.initial_state(1))  # type: ignore[operator]

    def step(observation: np.ndarray) -> object:
        with mode():
            action, *state[:] = policy(torch.from_numpy(observation).unsqueeze(0), *state)
        return action[0].numpy()

    return step


def plain_session(path: Path) -> Step:
    """``InferenceSession.run`` with default options apart from one thread: a plain export."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    hidden = np.zeros((3, 1, 128), np.float32)
    feeds = {"observation": np.zeros((1, 6), np.float32), "hidden": hidden}

    def step(observation: np.ndarray) -> object:
        feeds["observation"] = observation.reshape(1, -1)
        action, feeds["hidden"] = session.run(None, feeds)
        return action[0]

    return step


def runtime(path: Path) -> Step:
    policy = OnnxPolicy(path, robot="pendulum")
    return policy.act


def latencies_us(
    step: Step, observations: np.ndarray, steps: int, between: Callable[[], object] | None = None
) -> np.ndarray:
    """Time ``steps`` calls of ``step``; ``between`` runs untimed after each (a twin step)."""
    clock = time.perf_counter_ns
    spent = np.empty(steps)
    count = len(observations)
    for index in range(steps):
        observation = observations[index % count]
        started = clock()
        step(observation)
        spent[index] = clock() - started
        if between is not None:
            between()
    return spent / 1e3


def twin_stepper() -> Callable[[], object]:
    """One pendulum twin step per call (MuJoCo and the virtual MCU take the caches)."""
    env = gym.make("robotkit/Pendulum-v0")
    env.reset(seed=0)
    zero = np.zeros(1, np.float32)

    def between() -> object:
        _, _, terminated, truncated, _ = env.step(zero)
        if terminated or truncated:
            env.reset()
        return None

    return between


def load_ms(path: Path, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        OnnxPolicy(path, robot="pendulum")
        times.append(time.perf_counter() - started)
    return float(np.median(times) * 1e3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="timed steps per round")
    parser.add_argument("--rounds", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    policy = build_policy(TrainConfig(algo="r-td3").resolved()).eval()

    with tempfile.TemporaryDirectory() as directory:
        files = {
            "gru-op": export_policy(policy, Path(directory, "r-td3.onnx")),
            "matmul": export_policy(policy, Path(directory, "mm.onnx"), decompose_gru=True),
            "int8": export_policy(policy, Path(directory, "int8.onnx"), quantize="int8"),
        }
        driver = OnnxPolicy(files["gru-op"].path)
        plain = Path(directory, "plain.onnx")
        onnx.save(policy_graph(policy, tidy_graph=False), plain)
        observations = episode_observations("pendulum", False, lambda o: (driver.act(o), None))
        steppers: dict[str, Step] = {
            "torch eager": torch_eager(policy),
            "torch eager, no_grad": torch_eager(policy, torch.no_grad),
            "plain export, session.run": plain_session(plain),
            "OnnxPolicy.act": runtime(files["gru-op"].path),
            "OnnxPolicy.act, GRU as MatMuls": runtime(files["matmul"].path),
            "OnnxPolicy.act, int8": runtime(files["int8"].path),
        }
        samples: dict[str, list[np.ndarray]] = {name: [] for name in steppers}
        for step in steppers.values():  # warm-up
            latencies_us(step, observations, 300)
        for _ in range(args.rounds):
            for name, step in steppers.items():
                samples[name].append(latencies_us(step, observations, args.steps))

        torch_p50 = float(np.percentile(np.concatenate(samples["torch eager"]), 50))
        print(
            f"R-TD3 pendulum policy (GRU 3x128 bias-free, actor 256-256, obs 6), one thread, "
            f"{args.rounds} rounds x {args.steps} steps each; load average "
            f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
        )
        header = f"{'implementation':34s} {'p50 µs':>8s} {'p99 µs':>8s} {'vs torch':>9s}"
        print(f"{header} {'best round p50':>15s}")
        for name, rounds in samples.items():
            pooled = np.concatenate(rounds)
            p50, p99 = np.percentile(pooled, 50), np.percentile(pooled, 99)
            best = min(np.percentile(r, 50) for r in rounds)
            print(f"{name:34s} {p50:8.1f} {p99:8.1f} {torch_p50 / p50:8.1f}x {best:15.1f}")
        print(f"{'file':34s} {'size KiB':>8s} {'load ms':>8s}  {'max |Δaction| (episode)'}")
        for name, result in files.items():
            error, against = result.parity.max_abs, "torch"
            if result.quantization_error is not None:
                error, against = result.quantization_error.max_abs, "float file"
            print(
                f"{name:34s} {result.size_bytes / 1024:8.0f} {load_ms(result.path):8.1f}  "
                f"{error:.2g} vs {against}"
            )
        in_loop = ("torch eager", "OnnxPolicy.act", "OnnxPolicy.act, int8")
        between = twin_stepper()
        looped: dict[str, list[np.ndarray]] = {name: [] for name in in_loop}
        for _ in range(args.rounds):
            for name in in_loop:
                looped[name].append(latencies_us(steppers[name], observations, args.steps, between))
        print("in a control loop (one twin env step, untimed, between two policy steps):")
        loop_torch = float(np.percentile(np.concatenate(looped["torch eager"]), 50))
        for name, rounds in looped.items():
            pooled = np.concatenate(rounds)
            p50, p99 = np.percentile(pooled, 50), np.percentile(pooled, 99)
            print(f"{name:34s} {p50:8.1f} {p99:8.1f} {loop_torch / p50:8.1f}x")
        act = np.concatenate(samples["OnnxPolicy.act"])
        p50, p99 = np.percentile(act, 50), np.percentile(act, 99)
        verdict = [
            f"p50 <= 40 µs [{'met' if p50 <= 40 else 'MISSED'}]",
            f"p99 <= 200 µs [{'met' if p99 <= 200 else 'MISSED'}]",
            f">= 5x torch at p50 [{'met' if torch_p50 / p50 >= 5 else 'MISSED'}]",
        ]
        print("targets (OnnxPolicy.act): " + ", ".join(verdict))


if __name__ == "__main__":
    main()
