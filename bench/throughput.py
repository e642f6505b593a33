"""Training throughput: env steps/s with one gradient update per step.

robotkit ``td3`` and ``r-td3`` beside Stable-Baselines3 TD3 with the same networks
(256-256), batch 256, the same env (``robotkit/Pendulum-v0`` on its twin), the same torch
thread count, in one run; printed as ratios. robotkit runs with float32 products (the
default), with ``--matmul-precision bfloat16`` (hidden layers' products in bfloat16, which
CPUs with AMX or AVX512-BF16 do several times faster), and with bfloat16 and ``--compile``
(the update compiled by torch.compile; ``--compile-float32`` adds compiled float32). Also:
the GRU step's share of one env step (timed inside the loop), and the p50/p99 of one
update against the pendulum's 60 ms control period (every configuration in one process, in
turns, so that their times compare).

    python bench/throughput.py                  # a few thousand steps each (~5-8 min)
    python bench/throughput.py --steps 20000    # longer, steadier figures
    python bench/throughput.py --threads 2      # both cores
    python bench/throughput.py --repeats 3 --only td3@bfloat16+compile,sb3   # medians
    python bench/throughput.py --encoder-hidden 128,64   # r-td3 with two GRU widths too

Each contender runs in its own process (a fresh allocator and thread pool). robotkit tunes
glibc's malloc thresholds and flushes subnormal floats for itself (``robotkit.train.speed``);
SB3 is measured as it comes and, for reference, with the same two settings. A benchmark
prints figures; it asserts nothing. Numbers from a shared machine vary: compare the ratios
of one run, not absolute rates.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

import robotkit  # noqa: F401 - registers the envs
from robotkit.agents.encoder import NumpyStepper
from robotkit.robots import get_robot
from robotkit.train.config import TrainConfig
from robotkit.train.cpu import cpu_info
from robotkit.train.loop import Progress, Trainer
from robotkit.train.replay import Batch, ReplayBuffer

WARMUP = 256
"""Random steps before the first update (one batch), for every contender."""

PAPER_WIDTH = TrainConfig().encoder_hidden
"""The GRU's hidden width by default (the paper's 128); r-td3 contenders of other widths are
named ``r-td3@...:hWIDTH`` and labelled ``r-td3 hWIDTH``."""


Marks = list[tuple[int, float, float]]
"""(step, wall clock, process CPU time) samples."""


def rates_of(marks: Marks) -> tuple[float, float]:
    """(steps per wall second, steps per CPU second) from a little past warm-up to the end."""
    marks = [m for m in marks if m[0] >= WARMUP + 100]
    (s0, w0, c0), (s1, w1, c1) = marks[0], marks[-1]
    return (s1 - s0) / (w1 - w0), (s1 - s0) / (c1 - c0)


Rate = tuple[float, float, float]
"""(steps per wall second, steps per CPU second, ms of encoder steps per env step)."""


def robotkit_rate(
    algo: str,
    steps: int,
    threads: int,
    precision: str = "float32",
    compile_update: bool = False,
    encoder_hidden: int = PAPER_WIDTH,
) -> Rate:
    """Env steps/s of robotkit ``algo`` after warm-up (setup, the compile of a compiled
    update, which happens at the first updates, and checkpoints excluded), and the time the
    loop spent in encoder steps (the GRU's, for R-TD3) per env step, timed in the loop,
    where the update before it has evicted the GRU's weights from cache."""
    marks: Marks = []
    encoder_s = [0.0]
    encoder_marks: dict[int, float] = {}  # step → encoder seconds so far, at each mark

    def record(progress: Progress) -> None:
        marks.append((progress.step, time.perf_counter(), time.process_time()))
        encoder_marks[progress.step] = encoder_s[0]

    config = TrainConfig(
        algo=algo,
        steps=WARMUP + steps,
        warmup_steps=WARMUP,
        eval_interval=10**9,
        checkpoint_interval=10**9,
        buffer_size=WARMUP + steps + 100,
        torch_threads=threads,
        matmul_precision=precision,
        compile_update=compile_update,
        encoder_hidden=encoder_hidden,
    )
    untimed_step = NumpyStepper.step

    def timed_step(stepper: NumpyStepper, *args: Any) -> Any:
        start = time.perf_counter()
        result = untimed_step(stepper, *args)
        encoder_s[0] += time.perf_counter() - start
        return result

    NumpyStepper.step = timed_step  # type: ignore[method-assign,assignment]  # this process only
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, Path(tmp) / "run", progress=record, progress_interval_s=0.0)
        trainer.run_training()
    print(f"feature width {trainer.policy.encoder.feature_dim}")  # what actor and critic see
    marks = marks[:-1]  # the last mark may include the final checkpoint
    first, last = next(m[0] for m in marks if m[0] >= WARMUP + 100), marks[-1][0]
    encoder_ms = (encoder_marks[last] - encoder_marks[first]) / (last - first) * 1e3
    return (*rates_of(marks), encoder_ms)


def sb3_rate(steps: int, threads: int, tuned: bool = False) -> Rate | None:
    """Env steps/s of Stable-Baselines3 TD3 with the same nets and batch, after warm-up."""
    try:
        import gymnasium as gym
        from stable_baselines3 import TD3
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.noise import NormalActionNoise
    except ImportError:
        return None

    class Record(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.marks: Marks = []

        def _on_step(self) -> bool:
            if self.num_timesteps % 50 == 0:
                now = (time.perf_counter(), time.process_time())
                self.marks.append((self.num_timesteps, *now))
            return True

    torch.set_num_threads(threads)
    if tuned:
        from robotkit.train.speed import flush_denormals, tune_allocator

        tune_allocator()
        flush_denormals()
    env = gym.make("robotkit/Pendulum-v0")
    model = TD3(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        buffer_size=WARMUP + steps + 100,
        learning_starts=WARMUP,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
        policy_kwargs={"net_arch": [256, 256]},
        seed=0,
        device="cpu",
        verbose=0,
    )
    callback = Record()
    model.learn(total_timesteps=WARMUP + steps, callback=callback)
    env.close()
    return (*rates_of(callback.marks), 0.0)


def synthetic_replay(feature_dim: int, action_dim: int, rng: np.random.Generator) -> ReplayBuffer:
    """A replay filled with 10,000 random transitions in episodes of 500 steps: batches to
    time updates on (their values do not matter, their shapes and layout do)."""
    replay = ReplayBuffer(20_000, feature_dim, action_dim)
    replay.start_episode(np.zeros(feature_dim, np.float32))
    for t in range(10_000):
        replay.add(
            rng.uniform(-1, 1, action_dim).astype(np.float32),
            float(rng.normal()),
            False,
            rng.standard_normal(feature_dim).astype(np.float32),
            t % 500 == 499,
        )
        if t % 500 == 499:
            replay.start_episode(rng.standard_normal(feature_dim).astype(np.float32))
    return replay


def synthetic_batches(
    feature_dim: int, action_dim: int, rng: np.random.Generator, count: int = 50
) -> list[Batch]:
    """``count`` batches of 256 from a :func:`synthetic_replay`, drawn with ``rng``: what an
    update is timed on (sampling it anew each time would time the replay too)."""
    replay = synthetic_replay(feature_dim, action_dim, rng)
    return [replay.sample(256, rng) for _ in range(count)]


class UpdateVariant(NamedTuple):
    """One configuration of :func:`update_timings`."""

    algo: str
    precision: str = "float32"
    compile_update: bool = False
    encoder_hidden: int = PAPER_WIDTH


def update_timings(
    variants: dict[str, UpdateVariant], updates: int, threads: int, chunk: int = 50
) -> dict[str, np.ndarray]:
    """Times (ms) of ``updates`` single updates of every variant (label → variant), each on
    a filled replay of its own width, all in this process in turns of ``chunk`` updates
    (forward and backward in turn), so that a drifting machine slows all of them alike."""
    from robotkit.agents.policy import build_policy
    from robotkit.train.loop import make_agent

    torch.set_num_threads(threads)
    agents, batches = {}, {}
    for label, variant in variants.items():
        config = TrainConfig(
            algo=variant.algo,
            matmul_precision=variant.precision,
            compile_update=variant.compile_update,
            encoder_hidden=variant.encoder_hidden,
        ).resolved()
        policy = build_policy(config)
        rng = np.random.default_rng(0)
        agents[label] = make_agent(config, policy, rng)
        batches[label] = synthetic_batches(policy.encoder.feature_dim, policy.action_dim, rng)
        for step, batch in enumerate(batches[label]):  # compiles, warms the allocator
            agents[label].update(batch, step)
    times = {label: np.full(updates, np.nan) for label in variants}
    labels = list(variants)
    for turn, first in enumerate(range(0, updates, chunk)):
        for label in labels if turn % 2 == 0 else labels[::-1]:
            agent, its_batches = agents[label], batches[label]
            for step in range(first, min(first + chunk, updates)):
                start = time.perf_counter()
                agent.update(its_batches[step % len(its_batches)], step)
                times[label][step] = time.perf_counter() - start
    return {label: taken * 1e3 for label, taken in times.items()}


def update_gflop(algo: str, encoder_hidden: int = PAPER_WIDTH) -> float:
    """Matrix-product arithmetic of one update of ``algo`` on the pendulum, GFLOP, counted by
    torch's FLOP counter over two updates (one with the delayed actor step) of the agent."""
    from torch.utils.flop_counter import FlopCounterMode

    from robotkit.agents.policy import build_policy
    from robotkit.train.loop import make_agent

    # eager float32: the counter is a dispatch mode, which torch.compile refuses (and auto
    # compiles where bfloat16 is native)
    config = TrainConfig(
        algo=algo, encoder_hidden=encoder_hidden, matmul_precision="float32", compile_update=False
    ).resolved()
    assert config.batch_size is not None and config.policy_delay == 2
    policy = build_policy(config)
    agent = make_agent(config, policy, np.random.default_rng(0))
    rows, feature_dim, action_dim = config.batch_size, policy.encoder.feature_dim, policy.action_dim
    features = torch.randn(rows, feature_dim)
    actions = torch.rand(rows, action_dim) * 2 - 1
    batch = Batch(features, actions, torch.randn(rows, 1), features.flip(0), torch.zeros(rows, 1))
    with FlopCounterMode(display=False) as counter:
        agent.update(batch, 0)
        agent.update(batch, 1)
    return counter.get_total_flops() / 2 / 1e9


def product_gflops(threads: int, repeats: int = 300) -> float:
    """GFLOP/s of a float32 256x256 by 256x256 product, the networks' main one, here."""
    torch.set_num_threads(threads)
    a, b = torch.randn(256, 256), torch.randn(256, 256)
    out = torch.empty(256, 256)
    for _ in range(30):
        torch.mm(a, b, out=out)
    start = time.perf_counter()
    for _ in range(repeats):
        torch.mm(a, b, out=out)
    return 2 * 256**3 * repeats / (time.perf_counter() - start) / 1e9


def contender_rate(name: str, steps: int, threads: int) -> Rate | None:
    """Run one contender in a fresh Python process: its :data:`Rate`, None if absent."""
    command = [sys.executable, __file__, "--contender", name, "--steps", str(steps)]
    command += ["--threads", str(threads)]
    output = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    values = output.strip().splitlines()[-1].split()[1:]
    return None if values == ["none"] else (float(values[0]), float(values[1]), float(values[2]))


def measure(names: dict[str, str], steps: int, threads: int, repeats: int) -> dict[str, Rate]:
    """Each contender's :data:`Rate` (label → rate), the median over ``repeats`` rounds
    that run every contender in turn (so a drifting machine slows all of them alike)."""
    rounds: dict[str, list[Rate]] = {}
    for round_index in range(repeats):
        if repeats > 1:
            print(f"round {round_index + 1}/{repeats}", flush=True)
        for contender, label in names.items():
            rate = contender_rate(contender, steps, threads)
            if rate is not None:
                rounds.setdefault(label, []).append(rate)
                print(rate_line(label, rate), flush=True)
    rates = {label: median_rate(taken) for label, taken in rounds.items()}
    if repeats > 1:
        print(f"medians over {repeats} rounds:")
        for label, rate in rates.items():
            print(rate_line(label, rate))
    return rates


def median_rate(rates: list[Rate]) -> Rate:
    wall, cpu, encoder_ms = (float(np.median(column)) for column in zip(*rates, strict=True))
    return wall, cpu, encoder_ms


def rate_line(label: str, rate: Rate) -> str:
    line = f"{label:29s} {rate[0]:7.1f} /s wall  {rate[1]:7.1f} /CPU s"
    if "r-td3" in label:  # the GRU's share of a step, timed in the loop
        share = 100 * rate[2] / (1e3 / rate[0])
        line += f"   GRU step {rate[2] * 1e3:3.0f} us = {share:.1f}% (target <= 2%)"
    return line


def encoder_widths(text: str) -> list[int] | None:
    """The GRU widths of ``--encoder-hidden`` ("128,64"), None where one is not a positive
    whole number."""
    try:
        widths = [int(part) for part in text.split(",")]
    except ValueError:
        return None
    return widths if all(width > 0 for width in widths) else None


def r_td3_name(setting: str, width: int) -> str:
    """The contender name of r-td3 with ``setting`` ("@bfloat16+compile") and GRU ``width``."""
    return f"r-td3{setting}" + ("" if width == PAPER_WIDTH else f":h{width}")


def r_td3_label(width: int) -> str:
    """The label of r-td3 with GRU ``width``: r-td3, or r-td3 hWIDTH for another width."""
    return "r-td3" + ("" if width == PAPER_WIDTH else f" h{width}")


def run_contender(name: str, steps: int, threads: int) -> None:
    rate: Rate | None
    if name == "sb3":
        rate = sb3_rate(steps, threads)
    elif name == "sb3-tuned":
        rate = sb3_rate(steps, threads, tuned=True)
    else:
        name, _, width = name.partition(":h")
        name, _, compiled = name.partition("+")
        algo, _, precision = name.partition("@")
        rate = robotkit_rate(
            algo,
            steps,
            threads,
            precision or "float32",
            compiled == "compile",
            int(width) if width else PAPER_WIDTH,
        )
    print("RATE none" if rate is None else f"RATE {rate[0]} {rate[1]} {rate[2]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="timed steps per contender")
    parser.add_argument("--updates", type=int, default=1000, help="updates for the p99")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for all")
    parser.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3")
    parser.add_argument(
        "--compile-float32", action="store_true", help="also time compiled float32 updates"
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="rounds over the contenders, in turn; each rate is the median over rounds",
    )
    parser.add_argument(
        "--only", help="comma-separated contenders to run (e.g. td3@bfloat16+compile,sb3)"
    )
    parser.add_argument(
        "--encoder-hidden",
        default=str(PAPER_WIDTH),
        help=f"comma-separated GRU widths to run r-td3 with (default {PAPER_WIDTH}, the paper's)",
    )
    parser.add_argument("--contender", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.repeats < 1 or args.updates < 1:
        parser.error("--repeats and --updates must be at least 1")
    widths = encoder_widths(args.encoder_hidden)
    if widths is None:
        given = args.encoder_hidden
        parser.error(f"--encoder-hidden takes positive widths such as 128,64, not {given!r}")
    if args.contender:
        run_contender(args.contender, args.steps, args.threads)
        return

    print(f"CPU: {cpu_info().summary()}")
    print(f"torch {torch.__version__}, {args.threads} thread(s), {args.steps} timed steps each")
    settings = {"": "", "@bfloat16": " bf16", "@bfloat16+compile": " bf16 comp"}
    if args.compile_float32:
        settings["+compile"] = " comp"
    names: dict[str, str] = {}
    for setting, suffix in settings.items():
        names[f"td3{setting}"] = f"robotkit td3{suffix}"
        for width in widths:
            names[r_td3_name(setting, width)] = f"robotkit {r_td3_label(width)}{suffix}"
    if not args.no_sb3:
        names |= {"sb3": "SB3 TD3", "sb3-tuned": "SB3 TD3, tuned"}
    if args.only:
        chosen = args.only.split(",")
        unknown = sorted(set(chosen) - set(names))
        if unknown:
            parser.error(f"unknown contender(s) {', '.join(unknown)}; known: {', '.join(names)}")
        names = {name: label for name, label in names.items() if name in chosen}
    print("env steps/s with one update per step; 'per CPU s' divides by the process's CPU")
    print("time, which a busy shared machine disturbs less than wall time")
    rates = measure(names, args.steps, args.threads, args.repeats)

    def ratio(a: str, b: str) -> str:
        return f"{rates[a][0] / rates[b][0]:5.2f}x wall, {rates[a][1] / rates[b][1]:5.2f}x CPU"

    # issue #17's targets: 3x SB3 where bfloat16 is native (AMX), 2x on a CPU without it
    sb3_target = 3.0 if cpu_info().native_bfloat16 else 2.0
    for suffix in settings.values():
        td3 = f"robotkit td3{suffix}"
        if td3 not in rates:
            continue
        if "SB3 TD3" in rates:
            print(f"{td3 + ' / SB3 TD3:':40s}{ratio(td3, 'SB3 TD3')}   (target >= {sb3_target:g}x)")
        if "SB3 TD3, tuned" in rates:
            print(f"{td3 + ' / SB3 tuned:':40s}{ratio(td3, 'SB3 TD3, tuned')}")
        for width in widths:
            r_td3 = f"robotkit {r_td3_label(width)}{suffix}"
            if r_td3 in rates:
                print(f"{r_td3 + ' / td3:':40s}{ratio(r_td3, td3)}   (target >= 0.65x)")

    # what the arithmetic alone allows: the matrix-product limit of both algorithms
    gflop = {"td3": update_gflop("td3"), "r-td3": update_gflop("r-td3")}
    gflops = product_gflops(args.threads)
    limit = {algo: gflops / work for algo, work in gflop.items()}
    print(
        f"matrix products per update: td3 {gflop['td3']:.3f} GFLOP, r-td3 "
        f"{gflop['r-td3']:.3f} (ratio {gflop['td3'] / gflop['r-td3']:.2f}: what r-td3 / td3 "
        "tends to as both near the limit)"
    )
    for width in (w for w in widths if w != PAPER_WIDTH):
        work = update_gflop("r-td3", width)
        print(f"  {r_td3_label(width)}: {work:.3f} GFLOP (ratio {gflop['td3'] / work:.2f})")
    line = f"float32 products here: {gflops:.0f} GFLOP/s, so at most td3 {limit['td3']:.0f}"
    line += f" and r-td3 {limit['r-td3']:.0f} updates/s"
    if "SB3 TD3" in rates:
        line += f" (td3: {limit['td3'] / rates['SB3 TD3'][0]:.2f}x SB3's steps/s)"
    print(line)

    from robotkit.train.speed import flush_denormals, tune_allocator

    tune_allocator()
    flush_denormals()
    period_ms = get_robot("pendulum").control_period_s * 1e3
    # the fastest setting on this CPU: bfloat16 where it is native; where it is emulated,
    # bfloat16 would only time the emulation (about 20x slower), so float32 compiled
    precision, tag = ("bfloat16", "bf16") if cpu_info().native_bfloat16 else ("float32", "f32")
    variants = {"td3": UpdateVariant("td3"), "r-td3": UpdateVariant("r-td3")}
    if precision == "bfloat16":
        variants["td3 bf16"] = UpdateVariant("td3", precision)
    variants[f"td3 {tag} comp"] = UpdateVariant("td3", precision, True)
    for width in widths:
        label = f"{r_td3_label(width)} {tag} comp"
        variants[label] = UpdateVariant("r-td3", precision, True, width)
    times = update_timings(variants, args.updates, args.threads)
    print(f"one update, {args.updates} of each in turns of 50 (control period {period_ms:.0f} ms):")
    for label, taken in times.items():
        line = f"  {label:22s} p50 {np.percentile(taken, 50):6.2f} ms, "
        line += f"p99 {np.percentile(taken, 99):6.2f} ms"
        if label.startswith("r-td3") and label.endswith(f"{tag} comp"):
            ratio = np.median(times[f"td3 {tag} comp"]) / np.median(taken)
            line += f"   td3's p50 / this: {ratio:.2f}"
        print(line)


if __name__ == "__main__":
    main()
