"""The kit's TD3 beside Stable-Baselines3's TD3, same settings, same env, same evaluation.

    python bench/peer.py --device twin://hardware --seeds 0 1 2 --steps 200000 --jobs 2 \
        --out /work/runs/peer-hardware
    python bench/peer.py --device twin --seeds 0 --steps 60000 --learners td3 sb3-td3
    python bench/peer.py --summary-only --out /work/runs/peer-hardware

Learners (``--learners``): ``td3`` and ``r-td3`` are ``robotkit train pendulum --algo ...``
with the kit's defaults; ``sb3-td3`` is SB3's ``TD3("MlpPolicy")`` set as the kit's TD3 is:
``net_arch [256, 256]``, lr 3e-4, buffer 1M, ``learning_starts`` 25,000, batch 256, τ 0.005,
γ 0.99, one update per step, policy delay 2, target noise 0.2 clipped at 0.5,
``NormalActionNoise`` σ 0.1, one torch thread, on the same observations the kit's policy
sees: each field scaled by the kit's ``typical`` normalisation (``observation_normalisation``).
``sb3-crossq`` is sb3-contrib's ``CrossQ("MlpPolicy")`` (Bhatt et al., ICLR 2024: batch
renormalisation in the critics, no target networks) at sb3-contrib's own defaults (lr 1e-3,
Adam β1 0.5, batch 256, 100-step warm-up, policy delay 3, SAC's entropy tuning, a 256-256
actor) except the critics, 256-256 as the kit's (sb3-contrib's 1024-1024 is about 10x the
compute on one core; the authors report that 256-256 already works), on the same
observations: an anchor for what a newer sample-efficient learner does on the same task.

Evaluation is the kit's for both (``robotkit.train.loop``): every ``--eval-interval`` steps,
10 deterministic episodes on a second env, its first reset seeded ``seed + 100``, the
others chained through the twin's 2 s stop. Each run writes ``summary.json`` (its
evaluations, final and best) into its folder; ``--summary-only`` prints the table of the
runs in ``--out``. SB3 is a bench-only dependency (the ``dev`` extra). Prints figures,
asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import summary
from summary import summary_record

import robotkit  # noqa: F401 - registers the envs
from robotkit.train.loop import EVAL_SEED_OFFSET
from robotkit.train.report import read_curve

KIT_LEARNERS = ("td3", "r-td3")
SB3_LEARNERS = ("sb3-td3", "sb3-crossq")
LEARNERS = (*KIT_LEARNERS, *SB3_LEARNERS)
THRESHOLD = -500.0
"""An evaluation above this has swung the pendulum up in most of its episodes."""


class Run(NamedTuple):
    learner: str
    seed: int
    folder: Path


# -- SB3's side (a process of its own) -------------------------------------------------------


def sb3_model(learner: str, env: Any, seed: int) -> Any:
    """SB3's TD3 set as the kit's, or sb3-contrib's CrossQ at its defaults (module doc)."""
    if learner == "sb3-crossq":
        from sb3_contrib import CrossQ

        critics = {"pi": [256, 256], "qf": [256, 256]}
        return CrossQ(
            "MlpPolicy", env, policy_kwargs={"net_arch": critics}, device="cpu", seed=seed
        )
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    return TD3(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        buffer_size=1_000_000,
        learning_starts=25_000,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        policy_delay=2,
        target_policy_noise=0.2,
        target_noise_clip=0.5,
        action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
        policy_kwargs={"net_arch": [256, 256]},
        device="cpu",
        seed=seed,
    )


def sb3_train(
    learner: str, seed: int, steps: int, device: str, eval_interval: int, folder: Path
) -> None:
    """An SB3 learner (:func:`sb3_model`), evaluated as the kit evaluates; writes
    summary.json."""
    import gymnasium as gym
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from robotkit.agents.policy import observation_normalisation
    from robotkit.robots import get_robot

    torch.set_num_threads(1)
    mean, std = observation_normalisation(get_robot("pendulum"), "typical")

    def scaled_env() -> gym.Env[Any, Any]:
        env = gym.make("robotkit/Pendulum-v0", device=device)
        low = ((env.observation_space.low - mean) / std).astype(np.float32)  # type: ignore[attr-defined]
        high = ((env.observation_space.high - mean) / std).astype(np.float32)  # type: ignore[attr-defined]
        space = gym.spaces.Box(low, high, dtype=np.float32)
        return gym.wrappers.TransformObservation(
            env, lambda o: ((o - mean) / std).astype(np.float32), space
        )

    eval_env = scaled_env()
    evaluations: list[tuple[int, float, float]] = []

    class KitEvaluation(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_interval == 0:
                returns = [episode(seed + EVAL_SEED_OFFSET)]
                returns += [episode(None) for _ in range(9)]
                mean_return, std_return = float(np.mean(returns)), float(np.std(returns))
                evaluations.append((self.num_timesteps, mean_return, std_return))
                print(
                    f"  {learner} seed {seed}: step {self.num_timesteps:,} eval {mean_return:,.1f}",
                    file=sys.stderr,
                    flush=True,
                )
            return True

    def episode(reset_seed: int | None) -> float:
        obs, _ = eval_env.reset(seed=reset_seed)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = eval_env.step(action)
            total += float(reward)
            done = terminated or truncated
        return total

    model = sb3_model(learner, scaled_env(), seed)
    started = time.perf_counter()
    model.learn(total_timesteps=steps, callback=KitEvaluation())
    write_summary(folder, learner, seed, evaluations, time.perf_counter() - started)


# -- the kit's side ----------------------------------------------------------------------------


def kit_command(run: Run, args: argparse.Namespace) -> list[str]:
    command = [sys.executable, "-m", "robotkit", "train", "pendulum", "--algo", run.learner]
    command += ["--run-dir", str(run.folder / "run"), "--steps", str(args.steps), "--quiet"]
    command += ["--seed", str(run.seed), "--device", args.device, "--threads", "1"]
    command += ["--seed-replay", "none"]  # SB3 starts from an empty replay: so does the kit
    return [*command, "--eval-interval", str(args.eval_interval), *args.kit_options]


def write_summary(
    folder: Path, learner: str, seed: int, evaluations: list[tuple[int, float, float]], s: float
) -> None:
    record = summary_record(learner, seed, evaluations, THRESHOLD, seconds=round(s))
    summary.write_summary(folder / "summary.json", record)


def train_one(run: Run, args: argparse.Namespace) -> str:
    if (run.folder / "summary.json").is_file():
        return f"  {run.learner} seed {run.seed}: already trained"
    shutil.rmtree(run.folder, ignore_errors=True)
    run.folder.mkdir(parents=True)
    started = time.perf_counter()
    if run.learner in SB3_LEARNERS:
        command = [sys.executable, __file__, "--sb3-worker", run.learner, "--seeds", str(run.seed)]
        command += ["--steps", str(args.steps), "--device", args.device, "--out", str(run.folder)]
        command += ["--eval-interval", str(args.eval_interval)]
    else:
        command = kit_command(run, args)
    # stdout is the run's own; stderr passes through (SB3's evaluations as they come)
    done = subprocess.run(command, stdout=subprocess.PIPE, text=True, check=False)
    if done.returncode != 0:
        return f"  {run.learner} seed {run.seed} FAILED (exit {done.returncode}; its errors above)"
    if run.learner not in SB3_LEARNERS:
        curve = read_curve(run.folder / "run")
        rows = [
            (step, mean, math.nan)
            for step, mean in zip(curve.eval_steps, curve.eval_means, strict=True)
        ]
        write_summary(run.folder, run.learner, run.seed, rows, time.perf_counter() - started)
    return f"  {run.learner} seed {run.seed}: done in {time.perf_counter() - started:.0f} s"


def table(runs: list[Run], learners: list[str]) -> None:
    print(
        "\n| learner | final per seed | final mean ± std | best per seed | best mean | "
        f"first eval ≥ {THRESHOLD:g} |"
    )
    print("|---|---|---|---|---|---|")
    for learner in learners:
        summaries = [
            json.loads((r.folder / "summary.json").read_text())
            for r in runs
            if r.learner == learner and (r.folder / "summary.json").is_file()
        ]
        if not summaries:
            continue
        finals = [s["final"] for s in summaries]
        bests = [s["best"] for s in summaries]
        reached = [str(s["steps_to_threshold"] or "—") for s in summaries]
        print(
            f"| {learner} | {' / '.join(f'{f:,.0f}' for f in finals)} | "
            f"{np.mean(finals):,.0f} ± {np.std(finals):,.0f} | "
            f"{' / '.join(f'{b:,.0f}' for b in bests)} | {np.mean(bests):,.0f} | "
            f"{' / '.join(reached)} |"
        )


def main() -> None:
    arguments = sys.argv[1:]
    kit_options: list[str] = []
    if "--" in arguments:
        split = arguments.index("--")
        arguments, kit_options = arguments[:split], arguments[split + 1 :]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learners", nargs="+", choices=LEARNERS, default=["td3", "sb3-td3"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--device", default="twin://hardware")
    parser.add_argument("--eval-interval", type=int, default=10_000)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("runs/peer"))
    parser.add_argument("--summary-only", action="store_true")
    parser.add_argument("--sb3-worker", choices=SB3_LEARNERS, help=argparse.SUPPRESS)
    args = parser.parse_args(arguments)
    args.kit_options = kit_options
    if args.sb3_worker:
        learner = args.sb3_worker
        sb3_train(learner, args.seeds[0], args.steps, args.device, args.eval_interval, args.out)
        return
    # Seed by seed, so that a table cut short still pairs each learner's seeds.
    runs = [
        Run(learner, seed, args.out / f"{learner}-seed{seed}")
        for seed in args.seeds
        for learner in args.learners
    ]
    print(
        f"pendulum {args.device}, {args.steps:,} steps, seeds {args.seeds}, eval every "
        f"{args.eval_interval:,} steps; kit options {' '.join(kit_options) or 'none'}; runs in "
        f"{args.out}",
        flush=True,
    )
    if not args.summary_only:
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            for line in pool.map(lambda run: train_one(run, args), runs):
                print(line, flush=True)
    table(runs, args.learners)


if __name__ == "__main__":
    main()
