"""``robotkit train``: parses its options into TrainConfig fields, has ``robotkit.train``
plan the run and trains it (``robotkit plot``, ``report``, ``eval`` and ``encoder-memory``
live beside it, one module each)."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from robotkit.agents.registry import ALGORITHMS
from robotkit.cli.params import RobotName, SeedReplay, grad_clip, hidden_sizes, need_torch
from robotkit.cli.progress import ProgressDisplay, fmt_return, library_notes
from robotkit.errors import first_line
from robotkit.robots import get_robot

if TYPE_CHECKING:  # imported inside the command, as its other training imports are
    from robotkit.train.callbacks import Callback
    from robotkit.train.config import TrainConfig
    from robotkit.train.loop import TrainResult
    from robotkit.train.plan import RunPlan


@contextlib.contextmanager
def _stopping_signals() -> Iterator[None]:
    """SIGTERM (``kill``, a scheduler's stop) and SIGINT stop training as Ctrl-C does: a
    checkpoint is saved. SIGINT is set explicitly because a shell starts background jobs
    (``nohup ... &``) with it ignored."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class Interrupted(click.ClickException):
    """A run stopped by Ctrl-C (SIGINT): the shell's status for it, 130."""

    exit_code = 128 + signal.SIGINT.value


class Terminated(click.ClickException):
    """A run stopped by ``kill`` (SIGTERM): 143."""

    exit_code = 128 + signal.SIGTERM.value


def _stopped(message: str, interrupt: KeyboardInterrupt) -> click.ClickException:
    """The one-line error of a run stopped by a signal, exiting as the shell expects."""
    sigterm = bool(interrupt.args) and interrupt.args[0] == signal.SIGTERM.name
    return (Terminated if sigterm else Interrupted)(message)


def _session_callbacks(
    config: TrainConfig,
    run_dir: Path,
    stop_when_solved: bool,
    tensorboard: bool,
    eval_video: bool,
) -> list[Callback]:
    """The callbacks the train command's flags ask for (checked before the run starts)."""
    from robotkit.train.callbacks import EvalVideo, StopWhenSolved, TensorBoardLogger

    callbacks: list[Callback] = []
    if stop_when_solved:
        if get_robot(config.robot).solved_return is None:
            raise ValueError(f"--stop-when-solved: {config.robot} defines no solved return")
        callbacks.append(StopWhenSolved())
    if tensorboard:
        try:
            callbacks.append(TensorBoardLogger(run_dir / "tensorboard"))
        except ImportError as error:
            raise click.ClickException(str(error)) from error
    if eval_video:
        if not config.on_twin:
            raise ValueError(f"--eval-video renders the twin; {config.device} is a robot")
        callbacks.append(EvalVideo(run_dir / "videos"))
    return callbacks


@click.command()
@click.argument("robot", type=RobotName())
@click.option(
    "--algo",
    type=click.Choice(list(ALGORITHMS)),
    default=None,
    help="Algorithm [default: r-td3; on --resume: the run's].",
)
@click.option("--steps", type=click.IntRange(min=1), default=None, help="Total env steps.")
@click.option("--seed", type=int, default=None, help="Seed [default: 0].")
@click.option(
    "--run-dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Run directory [default: runs/ROBOT-ALGO-seedN-TIME].",
)
@click.option("--resume", is_flag=True, help="Continue the run in --run-dir from its checkpoint.")
@click.option(
    "--device", default=None, help="twin (default), twin://ideal, mqtt://..., serial://..."
)
@click.option(
    "--device-patience",
    "device_patience_s",
    type=click.FloatRange(min=0),
    default=None,
    help="Seconds to wait for a device that went silent (reconnecting with backoff) before "
    "the run stops, checkpoint saved; faults go to RUN/faults.csv [120; may change on "
    "--resume].",
)
@click.option(
    "--control-priority",
    type=click.IntRange(0, 99),
    default=None,
    help="Linux, a real robot: run the control loop under SCHED_RR at this priority (10 is "
    "a good value), so other work on a busy host cannot delay an action; the learner stays "
    "ordinary. Needs root or an rtprio limit [0: ordinary; may change on --resume].",
)
@click.option("--discrete", is_flag=True, help="Train on the robot's discrete env (dqn, r-dqn).")
@click.option(
    "--warmup-steps",
    type=click.IntRange(min=0),
    default=None,
    help="Steps before the first update, played at random [25000, DQN 10000], or by the "
    "--init-from policy [5000]; at most a quarter of --steps.",
)
@click.option("--batch-size", type=click.IntRange(min=1), default=None, help="[256; DQN 128]")
@click.option(
    "--learning-rate",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Adam, every network [3e-4; DQN 2.5e-4].",
)
@click.option(
    "--update-every",
    type=click.IntRange(min=1),
    default=None,
    help="One gradient update every this many env steps [1; DQN 10, on the pendulum 1].",
)
@click.option(
    "--updates-per-step",
    type=click.IntRange(min=1),
    default=None,
    help="Gradient updates each time they are due: an update-to-data ratio above 1, as "
    "REDQ and DroQ use [1].",
)
@click.option(
    "--hidden", default=None, callback=hidden_sizes, help="Actor/critic widths [256,256]."
)
@click.option(
    "--feature-init",
    type=click.Choice(["fan-in", "per-group"]),
    default=None,
    help="First layers: PyTorch's init over all inputs, or history and current inputs "
    "each at their own fan-in [fan-in; the pendulum's TD3 and DQN families: per-group].",
)
@click.option(
    "--grad-clip",
    default=None,
    callback=grad_clip,
    help="Max gradient norm or 'none' [r-td3, ra-td3, r-dqn: 0.1, except on the pendulum: "
    "none (docs/training.md); others none].",
)
@click.option(
    "--buffer-size", type=click.IntRange(min=2), default=None, help="Replay capacity [1000000]."
)
@click.option("--eval-interval", type=click.IntRange(min=1), default=None, help="[5000]")
@click.option("--eval-episodes", type=click.IntRange(min=1), default=None, help="[10]")
@click.option("--checkpoint-interval", type=click.IntRange(min=1), default=None, help="[10000]")
@click.option(
    "--observation-norm",
    type=click.Choice(["bounds", "typical", "none"]),
    default=None,
    help="Observations scaled by each field's bounds or its typical range [bounds; the "
    "pendulum's TD3 and DQN families: typical].",
)
@click.option("--encoder-hidden", type=click.IntRange(min=1), default=None, help="GRU width [128].")
@click.option("--encoder-layers", type=click.IntRange(min=1), default=None, help="GRU layers [3].")
@click.option(
    "--recurrent-scale",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Factor on the GRU's recurrent weights [1].",
)
@click.option(
    "--encoder-input-scale",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Factor on the GRU's input weights [1].",
)
@click.option("--encoder-seed", type=int, default=None, help="[--seed]")
@click.option("--stack-k", type=click.IntRange(min=1), default=None, help="stack-td3 history [4].")
@click.option(
    "--threads",
    "torch_threads",
    type=click.IntRange(min=1),
    default=None,
    help="torch threads [1; 2 is faster on an otherwise idle machine, far slower on a busy one].",
)
@click.option(
    "--matmul-precision",
    type=click.Choice(["auto", "float32", "bfloat16"]),
    default=None,
    help="TD3 family: hidden layers' products in bfloat16, fast only on AMX/AVX512-BF16 "
    "[auto: bfloat16 where the CPU has it natively, else float32].",
)
@click.option(
    "--compile/--no-compile",
    "compile_update",
    default=None,
    help="TD3 family: compile each update with torch.compile (faster after a 20-60 s "
    "compile; needs a C++ compiler; may change on --resume) [auto: where the products run "
    "in bfloat16 and a compiler is found; in float32, runs of 50k+ updates time both at "
    "start and keep the faster].",
)
@click.option(
    "--seed-replay",
    type=SeedReplay(),
    default=None,
    help="Start the replay with an earlier run's (same robot and encoder), a rollout's "
    "transitions (rollout --save-transitions DIR), planner[:N]: the sampling planner's N "
    "episodes (40) on the run's twin, played first (a few minutes), or none [planner for "
    "the pendulum's TD3 family on the plain twin from 100k steps on, else none].",
)
@click.option(
    "--init-from",
    type=click.Path(file_okay=False, path_type=str),
    default=None,
    help="Fine-tune: start the networks, optimiser state and encoder from this run's newest "
    "checkpoint (or one of its checkpoints/step_* folders), on --device; the replay starts "
    "afresh and the loaded policy plays the warm-up [5000 steps].",
)
@click.option(
    "--learner",
    type=click.Choice(["auto", "inline", "thread"]),
    default=None,
    help="Updates between env steps (inline) or beside the control loop (thread) "
    "[auto: thread on a real device].",
)
@click.option(
    "--fast-path",
    type=click.Choice(["on", "off"]),
    default=None,
    callback=lambda ctx, param, value: None if value is None else value == "on",
    help="TD3 family: the hand-written fused update, or its autograd reference "
    "(float32, slower) [on].",
)
@click.option(
    "--gamma",
    type=click.FloatRange(min=0, max=1, min_open=True),
    default=None,
    help="Discount factor [0.99].",
)
@click.option(
    "--n-step",
    type=click.IntRange(min=1),
    default=None,
    help="Env steps each replayed target sums before it bootstraps (n-step returns) [1].",
)
@click.option(
    "--tau",
    type=click.FloatRange(min=0, max=1, min_open=True),
    default=None,
    help="Polyak factor of the target networks (continuous algorithms) [0.005].",
)
@click.option(
    "--policy-noise",
    type=click.FloatRange(min=0),
    default=None,
    help="TD3 family: std of the target policy smoothing noise, in action units [0.2].",
)
@click.option(
    "--noise-clip",
    type=click.FloatRange(min=0),
    default=None,
    help="TD3 family: clip of the target smoothing noise [0.5].",
)
@click.option(
    "--policy-delay",
    type=click.IntRange(min=1),
    default=None,
    help="TD3 family: critic updates per actor and target update [2].",
)
@click.option(
    "--exploration-noise",
    "exploration",
    type=click.Choice(["gaussian", "pink", "ou"]),
    default=None,
    help="TD3/DDPG: the colour of the exploration noise: white Gaussian, pink (1/f) or "
    "Ornstein-Uhlenbeck [gaussian].",
)
@click.option(
    "--exploration-std",
    "exploration_noise",
    type=click.FloatRange(min=0),
    default=None,
    help="TD3/DDPG: per-step std of the exploration noise, in action units [0.1].",
)
@click.option(
    "--stop-when-solved",
    is_flag=True,
    help="Stop at the first evaluation that reaches the robot's solved return (checkpoint "
    "saved; --resume continues).",
)
@click.option(
    "--tensorboard",
    is_flag=True,
    help="TensorBoard events in RUN/tensorboard (pip install 'robotkit[tensorboard]').",
)
@click.option(
    "--eval-video",
    is_flag=True,
    help="A video of each evaluation's first episode in RUN/videos (twin only; "
    "pip install 'robotkit[video]').",
)
@click.option("--quiet", is_flag=True, help="No progress bar or lines.")
@click.option(
    "--config",
    "config_file",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    default=None,
    help="Settings from a file: TOML naming train's options (warmup-steps = 5000), or a "
    "run's config.json; options given here win.",
)
@click.option(
    "--dry-run",
    is_flag=True,
    help="Check the options and print the resolved config (JSON) without training or "
    "writing anything.",
)
def train(
    robot: str,
    run_dir: Path | None,
    resume: bool,
    discrete: bool,
    stop_when_solved: bool,
    tensorboard: bool,
    eval_video: bool,
    quiet: bool,
    config_file: Path | None,
    dry_run: bool,
    **fields: Any,
) -> None:
    """Train ALGO on ROBOT (its MuJoCo twin unless --device names hardware)."""
    need_torch()
    from robotkit.train.plan import plan_from_options

    command = click.get_current_context().command
    options = {param.name: param.opts[0] for param in command.params if param.name}
    plan: RunPlan | None = None
    display = ProgressDisplay()
    with _one_line_errors(display, robot, lambda: plan, fields.get("algo"), run_dir):
        plan = plan_from_options(robot, fields, run_dir, resume, config_file, discrete, options)
        if dry_run:
            if not quiet:
                click.echo(plan.config.to_json(), nl=False)
                for note in plan.config.default_notes():
                    click.echo(f"default for {plan.config.robot}: {note}", err=True)
            return
        callbacks = _session_callbacks(
            plan.config, plan.run_dir, stop_when_solved, tensorboard, eval_video
        )
        result = _train(plan, callbacks, display, quiet)
    _report(result)


def _train(
    plan: RunPlan, callbacks: list[Callback], display: ProgressDisplay, quiet: bool
) -> TrainResult:
    """Announce the run (unless quiet) and train it, signals stopping it as Ctrl-C does."""
    from robotkit.train.loop import train as run_training

    if not quiet:
        config = plan.config
        doing = "resuming" if plan.resume else "training"
        click.echo(f"{doing} {config.robot} {config.algo} in {plan.run_dir}", err=True)
        for warning in plan.short_run_warnings():
            click.echo(f"warning: {warning}", err=True)
        if config.compile_update:
            click.echo(
                "--compile: the first updates compile (20-60 s; cached for later runs)", err=True
            )
    with _stopping_signals(), library_notes(display):
        return run_training(plan, progress=None if quiet else display, callbacks=callbacks)


@contextlib.contextmanager
def _one_line_errors(
    display: ProgressDisplay,
    robot: str,
    planned: Any,
    algo: str | None,
    run_dir: Path | None,
) -> Iterator[None]:
    """Every way a run ends early as one line (and the shell's status for a signal), with
    the command that resumes it where it can be resumed; ``planned()`` is the plan once
    made."""
    from robotkit.agents.fast.compiled import UpdateCompileError
    from robotkit.devices import DeviceError
    from robotkit.train.loop import TrainingStopped
    from robotkit.video import VideoError

    def resume_with(run: Path) -> str:
        plan = planned()
        named = plan.config.algo if plan is not None else algo
        return f"resume with: robotkit train {robot} --algo {named} --run-dir {run} --resume"

    try:
        yield
    except TrainingStopped as stopped:
        display.close()
        message = f"{stopped}; {resume_with(stopped.run_dir)}"
        if isinstance(stopped.__cause__, KeyboardInterrupt):
            raise _stopped(message, stopped.__cause__) from stopped
        raise click.ClickException(message) from stopped
    except KeyboardInterrupt as interrupt:  # during start-up, before the first step
        display.close()
        plan = planned()
        folder: Path | None = plan.run_dir if plan is not None else run_dir
        then = "nothing was kept, so the same command starts the run"
        if folder is not None and (folder / "config.json").is_file():
            then = resume_with(folder)
        raise _stopped(f"interrupted during start-up; {then}", interrupt) from interrupt
    except (ValueError, OSError, DeviceError, UpdateCompileError, VideoError) as error:
        display.close()
        raise click.ClickException(first_line(error)) from error
    except ImportError as error:  # a device transport that is not installed
        display.close()
        plan = planned()
        device = plan.config.device if plan is not None else None
        raise click.ClickException(f"cannot open device {device!r}: {error}") from error
    display.close()


def _report(result: TrainResult) -> None:
    if result.stopped_by is not None:
        click.echo(f"stopped by {result.stopped_by} at step {result.steps:,}", err=True)
    click.echo(
        f"{result.steps:,} steps, {result.episodes} episodes; last eval "
        f"{fmt_return(result.last_eval_mean)} ± {fmt_return(result.last_eval_std)}; "
        f"run dir {result.run_dir}"
    )
