"""Does riding through device faults cost learning? The same runs with and without faults.

    python bench/interrupted.py --seeds 0 1 --steps 80000 --fault-every 5000 --jobs 2 \
        --out /work/runs/interrupted
    python bench/interrupted.py --seed-replay RUNS/mpc-transitions ...   # planner-seeded

Each seed trains twice on the in-process twin (``robotkit.train``, the kit's defaults): once
clean, once with the device going silent about every ``--fault-every`` env steps, at a drawn
(seeded) point of an episode (a ``DeviceTimeout`` raised by the training env, as a lost link
raises it). The faulted run
rides through each fault as on a robot (``robotkit.train.link``: the cut episode kept in
replay, nothing bootstrapped across the gap, the env reopened and reset). Prints the
evaluations of both at the same steps, and the noise to judge their difference by: the
spread over seeds of the clean runs at that step (a fault changes the run's course from
there on, as another seed would). Each run writes ``summary.json``. Prints figures, asserts
nothing (issue #29's third target).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

KINDS = ("clean", "faulted")


class SilentEvery:
    """A training env that goes silent about every ``every`` env steps of the run, at a
    drawn point of an episode (seeded): a fault every 5,000 steps exactly would always land
    on a 500-step episode's last step and cut nothing short."""

    steps = 0
    """Env steps over every env of the run (reopened ones too)."""
    next_fault = 0
    rng = np.random.default_rng(0)

    def __init__(self, env: Any, every: int) -> None:
        self.env, self.every = env, every
        if not SilentEvery.next_fault:
            SilentEvery.next_fault = self._after(0)

    def _after(self, step: int) -> int:
        return step + self.every + int(SilentEvery.rng.integers(-self.every // 2, self.every // 2))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def step(self, action: Any) -> Any:
        from robotkit.devices import DeviceTimeout

        SilentEvery.steps += 1
        if SilentEvery.steps >= SilentEvery.next_fault:
            SilentEvery.next_fault = self._after(SilentEvery.steps)
            raise DeviceTimeout(f"silent at env step {SilentEvery.steps} (bench/interrupted.py)")
        return self.env.step(action)


def train_worker(kind: str, seed: int, args: argparse.Namespace, folder: Path) -> None:
    """One run in this process; its summary.json into ``folder``."""
    from robotkit.train import TrainConfig, loop
    from robotkit.train.rundir import RunDir

    if kind == "faulted":
        real_make_env, opened = loop.make_env, [0]

        def make_env(config: Any) -> Any:
            opened[0] += 1
            env = real_make_env(config)
            # the run opens its training env, then its evaluation env, then reopens the
            # training env after each fault: the evaluation env (the second) stays clean
            return env if opened[0] == 2 else SilentEvery(env, args.fault_every)

        loop.make_env = make_env  # type: ignore[assignment]
    config = TrainConfig(
        robot="pendulum",
        algo="td3",
        steps=args.steps,
        seed=seed,
        eval_interval=args.eval_interval,
        torch_threads=1,
        seed_replay=args.seed_replay,
    )
    started = time.perf_counter()
    resume = (folder / "run" / "config.json").is_file()  # a worker cut off before: go on
    if resume:
        config = RunDir.open(folder / "run").config
    SilentEvery.rng = np.random.default_rng(seed)
    trainer = loop.Trainer(config, folder / "run", resume=resume)
    result = trainer.run_training()
    summary = {
        "kind": kind,
        "seed": seed,
        "faults": trainer.link.faults,
        "downtime_s": round(trainer.link.downtime_s, 1),
        "replay_transitions": trainer.replay.transitions,
        "seconds": round(time.perf_counter() - started),
        "evaluations": [[step, round(mean, 2)] for step, mean, _ in result.evaluations],
    }
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")


def run_one(kind: str, seed: int, args: argparse.Namespace) -> str:
    folder = args.out / f"{kind}-seed{seed}"
    if (folder / "summary.json").is_file():
        return f"  {kind} seed {seed}: already trained"
    folder.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, __file__, "--worker", kind, "--seeds", str(seed)]
    command += ["--steps", str(args.steps), "--fault-every", str(args.fault_every)]
    command += ["--eval-interval", str(args.eval_interval)]
    if args.seed_replay is not None:
        command += ["--seed-replay", args.seed_replay]
    done = subprocess.run([*command, "--out", str(folder)], check=False)
    if done.returncode:
        return f"  {kind} seed {seed} FAILED (exit {done.returncode})"
    return f"  {kind} seed {seed}: done"


def table(args: argparse.Namespace) -> None:
    summaries = {
        (kind, seed): json.loads(path.read_text())
        for kind in KINDS
        for seed in args.seeds
        if (path := args.out / f"{kind}-seed{seed}" / "summary.json").is_file()
    }
    if not summaries:
        print("no finished runs in", args.out)
        return
    for (kind, seed), summary in sorted(summaries.items()):
        print(
            f"{kind} seed {seed}: {summary['faults']} faults ridden through, "
            f"{summary['downtime_s']} s down, {summary['replay_transitions']:,} transitions "
            f"in replay, {summary['seconds']} s"
        )
    curves = {key: dict(map(tuple, s["evaluations"])) for key, s in summaries.items()}
    steps = sorted(set.intersection(*(set(curve) for curve in curves.values())))
    print(
        "\n| step | clean, per seed | faulted, per seed | faulted − clean (mean) "
        "| clean spread (std) |"
    )
    print("|---|---|---|---|---|")
    for step in steps:
        clean = [curves["clean", seed][step] for seed in args.seeds if ("clean", seed) in curves]
        faulted = [curves["faulted", s][step] for s in args.seeds if ("faulted", s) in curves]
        print(
            f"| {step:,} | {' / '.join(f'{v:,.0f}' for v in clean)} | "
            f"{' / '.join(f'{v:,.0f}' for v in faulted)} | "
            f"{np.mean(faulted) - np.mean(clean):+,.0f} | {np.std(clean):,.0f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--steps", type=int, default=80_000)
    parser.add_argument("--fault-every", type=int, default=5_000, help="mean env steps apart")
    parser.add_argument("--eval-interval", type=int, default=10_000)
    parser.add_argument(
        "--seed-replay",
        default=None,
        help="train --seed-replay for every run (a planner's transitions: the runs reach "
        "their plateau sooner, where a difference is easier to see than mid swing-up)",
    )
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("runs/interrupted"))
    parser.add_argument("--summary-only", action="store_true")
    parser.add_argument("--worker", choices=KINDS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        train_worker(args.worker, args.seeds[0], args, args.out)
        return
    print(
        f"pendulum twin, td3, {args.steps:,} steps, seeds {args.seeds}, a fault every "
        f"{args.fault_every:,} env steps in the faulted runs; runs in {args.out}",
        flush=True,
    )
    if not args.summary_only:
        runs = [(kind, seed) for seed in args.seeds for kind in KINDS]
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            for line in pool.map(lambda run: run_one(*run, args), runs):
                print(line, flush=True)
    table(args)


if __name__ == "__main__":
    main()
