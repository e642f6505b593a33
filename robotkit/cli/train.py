"""``robotkit train``, ``robotkit plot`` and ``robotkit encoder-memory``: thin shells over
``robotkit.train``."""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import statistics
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from robotkit.agents.registry import ALGORITHMS, get_algo
from robotkit.cli.params import RobotName
from robotkit.cli.progress import ProgressDisplay, fmt_return, library_notes
from robotkit.robots import get_robot, robot_names

if TYPE_CHECKING:  # imported inside the command, as its other training imports are
    from robotkit.train.callbacks import Callback
    from robotkit.train.config import TrainConfig


def _need_torch() -> None:
    try:
        import torch  # noqa: F401
    except ImportError as error:
        raise click.ClickException(
            "training needs PyTorch: pip install 'robotkit[train]'"
        ) from error


def _hidden(value: str | None) -> tuple[int, ...] | None:
    if value is None:
        return None
    try:
        sizes = tuple(int(part) for part in value.split(","))
    except ValueError:
        raise click.BadParameter(
            f"expected comma-separated widths like 256,256, got {value!r}"
        ) from None
    return sizes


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


def _short_run_warnings(config: TrainConfig) -> list[str]:
    """What a run this short will not do: learn, record an episode, an evaluation."""
    episode = get_robot(config.robot).max_episode_steps
    warnings = []
    assert config.warmup_steps is not None and config.batch_size is not None
    learning_starts = max(config.warmup_steps, config.batch_size)
    if config.steps <= learning_starts:
        warnings.append(
            f"{config.steps:,} steps end inside the {learning_starts:,}-step random warm-up: "
            "no gradient update will be made; lower --warmup-steps or raise --steps"
        )
    if config.steps < episode:
        warnings.append(
            f"{config.steps:,} steps is less than one {episode}-step episode: no episode "
            "return will be recorded"
        )
    if config.steps < config.eval_interval:
        warnings.append(
            f"{config.steps:,} steps is less than the evaluation interval "
            f"({config.eval_interval:,}): no evaluation, and no best policy, will be recorded"
        )
    return warnings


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


def _grad_clip(value: str | None) -> float | None:
    if value is None:
        return None
    if value.lower() in ("none", "off"):
        return 0.0
    try:
        return float(value)
    except ValueError:
        raise click.BadParameter(f"expected a number or 'none', got {value!r}") from None


# option name -> TrainConfig field, for the options that shape a run (fixed on --resume)
_SHAPING = {
    "warmup_steps": "warmup_steps",
    "batch_size": "batch_size",
    "learning_rate": "learning_rate",
    "update_every": "update_every",
    "hidden": "hidden",
    "feature_init": "feature_init",
    "grad_clip": "grad_clip",
    "buffer_size": "buffer_size",
    "eval_interval": "eval_interval",
    "eval_episodes": "eval_episodes",
    "checkpoint_interval": "checkpoint_interval",
    "observation_norm": "observation_norm",
    "encoder_hidden": "encoder_hidden",
    "encoder_layers": "encoder_layers",
    "recurrent_scale": "recurrent_scale",
    "encoder_input_scale": "encoder_input_scale",
    "encoder_seed": "encoder_seed",
    "stack_k": "stack_k",
    "threads": "torch_threads",
    "matmul_precision": "matmul_precision",
    "learner": "learner",
    "seed_replay": "seed_replay",
    "fast_path": "fast_path",
    "gamma": "gamma",
    "exploration_noise": "exploration",
    "exploration_std": "exploration_noise",
}


def _refuse_changes(stored: TrainConfig, given: dict[str, Any]) -> None:
    """ValueError naming the options in ``given`` (option name → value) whose value differs
    from the run's ``stored`` config: the same command line with --resume added is fine."""
    changed: dict[str, str] = {}  # option → the run's field=value
    for name, value in given.items():
        field = _SHAPING.get(name, name)
        recorded = getattr(stored, field)
        if value != recorded:
            changed[name] = f"{field}={recorded!r}"
    if changed:
        names = ", ".join("--" + name.replace("_", "-") for name in changed)
        raise ValueError(
            f"{names} cannot change on --resume (the run has {', '.join(changed.values())}; "
            "only --steps, --device and --compile may change)"
        )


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
    type=click.FloatRange(min=0),
    default=None,
    help="Seconds to wait for a device that went silent (reconnecting with backoff) before "
    "the run stops, checkpoint saved; faults go to RUN/faults.csv [120; may change on "
    "--resume].",
)
@click.option("--discrete", is_flag=True, help="Train on the robot's discrete env (dqn, r-dqn).")
@click.option(
    "--warmup-steps",
    type=click.IntRange(min=0),
    default=None,
    help="Random-action steps first [25000, DQN 10000; at most a quarter of --steps].",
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
    help="One gradient update every this many env steps [1; DQN 10].",
)
@click.option("--hidden", default=None, help="Actor/critic widths [256,256].")
@click.option(
    "--feature-init",
    type=click.Choice(["fan-in", "per-group"]),
    default=None,
    help="First layers: PyTorch's init over all inputs, or history and current inputs "
    "each at their own fan-in [fan-in].",
)
@click.option(
    "--grad-clip",
    default=None,
    help="Max gradient norm or 'none' [r-td3, ra-td3, r-dqn: 0.1, except pendulum "
    "r-td3/ra-td3: none (docs/training.md); others none].",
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
    help="[bounds]",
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
    type=click.Path(file_okay=False, exists=True),
    default=None,
    help="Start from the replay of an earlier run (same robot and encoder).",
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
    "--exploration-noise",
    type=click.Choice(["gaussian", "pink", "ou"]),
    default=None,
    help="TD3/DDPG: the colour of the exploration noise: white Gaussian, pink (1/f) or "
    "Ornstein-Uhlenbeck [gaussian].",
)
@click.option(
    "--exploration-std",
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
    algo: str | None,
    steps: int | None,
    seed: int | None,
    run_dir: Path | None,
    resume: bool,
    device: str | None,
    discrete: bool,
    compile_update: bool | None,
    device_patience: float | None,
    stop_when_solved: bool,
    tensorboard: bool,
    eval_video: bool,
    quiet: bool,
    config_file: Path | None,
    dry_run: bool,
    **options: Any,
) -> None:
    """Train ALGO on ROBOT (its MuJoCo twin unless --device names hardware)."""
    _need_torch()
    from robotkit.agents.fast.compiled import UpdateCompileError
    from robotkit.devices import DeviceError
    from robotkit.train.config import TrainConfig
    from robotkit.train.config_file import read_config_file
    from robotkit.train.loop import TrainingStopped
    from robotkit.train.loop import train as run_training
    from robotkit.train.rundir import RunDir
    from robotkit.video import VideoError

    display = ProgressDisplay()

    try:
        options["hidden"] = _hidden(options["hidden"])
        options["grad_clip"] = _grad_clip(options["grad_clip"])
        given = {name: value for name, value in options.items() if value is not None}
        if resume:
            if run_dir is None:
                raise ValueError("--resume needs --run-dir")
            if config_file is not None:
                raise ValueError("--config sets up a new run; --resume goes on with the run's own")
            run = RunDir.open(run_dir)
            stored = run.config
            algo = algo or stored.algo
            run.check_matches(robot, algo)
            _refuse_changes(stored, {**given, **({"seed": seed} if seed is not None else {})})
            config = dataclasses.replace(
                stored,
                steps=steps or stored.steps,
                device=device or stored.device,
                compile_update=compile_update,
                device_patience_s=stored.device_patience_s
                if device_patience is None
                else device_patience,
            )  # the loop takes RESUMABLE_FIELDS from it
            planned = stored.resumed_with(config)
        else:
            from_file = read_config_file(config_file, robot) if config_file else {}
            file_algo, file_seed = from_file.pop("algo", "r-td3"), from_file.pop("seed", 0)
            file_device, file_compile = (
                from_file.pop("device", None),
                from_file.pop("compile_update", None),
            )
            algo, device = algo or file_algo, device or file_device
            seed = file_seed if seed is None else seed
            compile_update = file_compile if compile_update is None else compile_update
            if discrete and not get_algo(algo).discrete:
                raise ValueError(
                    f"{algo} needs continuous actions; on the discrete env use "
                    + " or ".join(a for a, i in ALGORITHMS.items() if i.discrete)
                )
            fields: dict[str, Any] = {**from_file}
            fields.update({_SHAPING[name]: value for name, value in given.items()})
            if steps:
                fields["steps"] = steps
            if device_patience is not None:
                fields["device_patience_s"] = device_patience
            config = TrainConfig(
                robot=robot,
                algo=algo,
                seed=seed if seed is not None else 0,
                device=device or "twin",
                compile_update=compile_update,
                **fields,
            )
            planned = config.resolved()  # a bad value is reported before anything is announced
            if run_dir is None:
                stamp = time.strftime("%Y%m%d-%H%M%S")
                task = robot.replace(":", "-").replace("/", "-")
                run_dir = Path("runs") / f"{task}-{algo}-seed{config.seed}-{stamp}"

        if dry_run:
            if not quiet:
                click.echo(planned.to_json(), nl=False)
            return
        callbacks = _session_callbacks(planned, run_dir, stop_when_solved, tensorboard, eval_video)
        if not quiet:
            click.echo(
                f"{'resuming' if resume else 'training'} {robot} {algo} in {run_dir}", err=True
            )
            for warning in _short_run_warnings(planned):
                click.echo(f"warning: {warning}", err=True)
            if planned.compile_update:
                click.echo(
                    "--compile: the first updates compile (20-60 s; cached for later runs)",
                    err=True,
                )
        with _stopping_signals(), library_notes(display):
            result = run_training(
                config,
                run_dir,
                resume=resume,
                progress=None if quiet else display,
                callbacks=callbacks,
            )
    except TrainingStopped as stopped:
        display.close()
        message = (
            f"{stopped}; resume with: robotkit train {robot} --algo {algo} "
            f"--run-dir {stopped.run_dir} --resume"
        )
        if isinstance(stopped.__cause__, KeyboardInterrupt):
            raise _stopped(message, stopped.__cause__) from stopped
        raise click.ClickException(message) from stopped
    except KeyboardInterrupt as interrupt:  # during start-up, before the first step
        display.close()
        kept = run_dir is not None and (run_dir / "config.json").is_file()
        then = (
            f"resume with: robotkit train {robot} --algo {algo} --run-dir {run_dir} --resume"
            if kept
            else "nothing was kept, so the same command starts the run"
        )
        raise _stopped(f"interrupted during start-up; {then}", interrupt) from interrupt
    except (ValueError, OSError, DeviceError, UpdateCompileError, VideoError) as error:
        display.close()
        raise click.ClickException(str(error).splitlines()[0]) from error
    except ImportError as error:  # a device transport that is not installed
        display.close()
        raise click.ClickException(f"cannot open device {device!r}: {error}") from error
    display.close()
    if result.stopped_by is not None:
        click.echo(f"stopped by {result.stopped_by} at step {result.steps:,}", err=True)
    click.echo(
        f"{result.steps:,} steps, {result.episodes} episodes; last eval "
        f"{fmt_return(result.last_eval_mean)} ± {fmt_return(result.last_eval_std)}; "
        f"run dir {result.run_dir}"
    )


@click.command()
@click.argument(
    "run_dirs", nargs=-1, required=True, type=click.Path(file_okay=False, path_type=Path)
)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=Path("curves.png"),
    show_default=True,
)
@click.option("--title", default=None)
def plot(run_dirs: tuple[Path, ...], output: Path, title: str | None) -> None:
    """Draw the learning curves of one or more RUN_DIRS into one PNG."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as error:
        raise click.ClickException(
            "plotting needs matplotlib: pip install 'robotkit[train]'"
        ) from error
    from robotkit.train.plot import plot_runs

    try:
        path = plot_runs(run_dirs, output, title)
    except (ValueError, OSError) as error:
        raise click.ClickException(str(error).splitlines()[0]) from error
    click.echo(f"wrote {path}")


@click.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the table (Markdown) here.",
)
@click.option(
    "--curves",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write one learning-curve PNG per task into this folder (needs matplotlib).",
)
def report(paths: tuple[Path, ...], output: Path | None, curves: Path | None) -> None:
    """A table in the paper's form over the run directories in PATHS (runs, or folders of
    runs such as a sweep's): per algorithm and task, final and best evaluation (mean ± std
    over seeds), the top-5 seeds' best, steps until solved, mean abs(Δaction), safety trips."""
    _need_torch()
    from robotkit.train.report import markdown_table, plot_curves, read_curves, rows_of
    from robotkit.train.report import stopped_short as short_of

    try:
        runs = read_curves(paths)
        rows = rows_of(runs)
        table = markdown_table(rows)
        if output is not None:
            from robotkit.atomic import atomic_write_text

            atomic_write_text(output, table + "\n")
        written = plot_curves(rows, curves) if curves is not None else []
    except (ValueError, OSError) as error:
        raise click.ClickException(str(error).splitlines()[0]) from error
    click.echo(table)
    short = short_of(runs)
    if short:
        names = ", ".join(curve.describe_progress() for curve in short)
        click.echo(f"warning: left out {len(short)} run(s) short of their steps: {names}", err=True)
    for path in [*([output] if output else []), *written]:
        click.echo(f"wrote {path}", err=True)


@click.command("encoder-memory")
@click.argument("run_dir", required=False, type=click.Path(file_okay=False, path_type=Path))
@click.option("--robot", type=click.Choice(robot_names()), default="pendulum", show_default=True)
@click.option("--hidden", type=click.IntRange(min=1), default=128, show_default=True)
@click.option("--layers", type=click.IntRange(min=1), default=3, show_default=True)
@click.option("--recurrent-scale", type=float, default=1.0, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--episode-steps", type=click.IntRange(min=10), default=500, show_default=True)
@click.option("--max-lag", type=click.IntRange(min=1), default=100, show_default=True)
@click.option("--threshold", type=float, default=0.01, show_default=True)
@click.option("--device", default="twin", show_default=True)
def encoder_memory(
    run_dir: Path | None,
    robot: str,
    hidden: int,
    layers: int,
    recurrent_scale: float,
    seed: int,
    episode_steps: int,
    max_lag: int,
    threshold: float,
    device: str,
) -> None:
    """How many steps back a frozen GRU's encoding still reflects an observation.

    Uses RUN_DIR's encoder, or a fresh one from the options. Records a random-action
    trajectory on ROBOT, perturbs one observation and measures the encoding's change k
    steps later, relative to its peak.
    """
    _need_torch()
    from robotkit.train.memory import memory_of

    try:
        report, description = memory_of(
            run_dir,
            robot,
            hidden,
            layers,
            recurrent_scale,
            seed,
            episode_steps,
            max_lag,
            threshold,
            device,
        )
    except (ValueError, OSError) as error:
        raise click.ClickException(str(error).splitlines()[0]) from error
    click.echo(description)
    click.echo(report.table(every=max(1, max_lag // 20)))
    click.echo(report.describe())


def _evaluate_on_devices(
    run_dir: Path, episodes: int, checkpoint: str, seed: int | None, devices: tuple[str, ...]
) -> None:
    """``eval`` with several devices: each device's episodes, then the table."""
    from robotkit.cli.scores import DeviceScore, device_table, episode_score
    from robotkit.devices import DeviceError
    from robotkit.train.episode_info import LastInfo
    from robotkit.train.loop import EVAL_SEED_OFFSET, evaluate, make_env
    from robotkit.train.rundir import RunDir

    scores = []
    try:
        run = RunDir.open(run_dir)
        policy = run.load_policy(checkpoint)
        spec = get_robot(run.config.robot)
        first_seed = run.config.seed + EVAL_SEED_OFFSET if seed is None else seed
        for device in devices:
            env = LastInfo(make_env(dataclasses.replace(run.config, device=device)))
            try:
                _, _, returns = evaluate(policy, env, episodes, first_seed)
                ends = env.episodes()
            finally:
                env.close()
            score = DeviceScore(
                device,
                tuple(
                    episode_score(spec, episode_return, observation, info)
                    for episode_return, (observation, info) in zip(returns, ends, strict=True)
                ),
            )
            scores.append(score)
            click.echo(f"{device}: mean return {score.cells()[1]} over {episodes} episodes")
    except (ValueError, OSError, DeviceError) as error:
        raise click.ClickException(str(error).splitlines()[0]) from error
    click.echo(f"{run.config.robot} {run.config.algo}, first reset seeded {first_seed}:")
    for line in device_table(scores):
        click.echo(line)


@click.command("eval")
@click.argument("run_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True)
@click.option(
    "--checkpoint",
    default="latest",
    show_default=True,
    help="'latest', 'best' or a step_... folder.",
)
@click.option("--seed", type=int, default=None, help="Seed of the first reset [the run's + 100].")
@click.option(
    "--device",
    "devices",
    multiple=True,
    help="twin, twin://hardware, mqtt://..., serial://... [the run's device]; give several "
    "for a row per device (mean ± std, episodes ended upright, distance).",
)
@click.option(
    "--video",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the first episode's frames: .mp4 or .gif (pip install 'robotkit[video]'), or "
    "a folder of PNG frames (.png or no suffix). Twin only.",
)
def evaluate_run(
    run_dir: Path,
    episodes: int,
    checkpoint: str,
    seed: int | None,
    devices: tuple[str, ...],
    video: Path | None,
) -> None:
    """Evaluate the policy of RUN_DIR without exploration and print each episode's return
    (with several --device: a row per device)."""
    _need_torch()
    if len(devices) > 1:
        if video is not None:
            raise click.ClickException("--video records one device: give one --device")
        _evaluate_on_devices(run_dir, episodes, checkpoint, seed, devices)
        return
    device = devices[0] if devices else None
    from robotkit.devices import DeviceError
    from robotkit.train.episode_info import EPISODE_FIGURES, LastInfo
    from robotkit.train.loop import EVAL_SEED_OFFSET, evaluate, make_env
    from robotkit.train.rundir import RunDir
    from robotkit.video import VideoError, check_video_target, write_video

    try:
        run = RunDir.open(run_dir)
        policy = run.load_policy(checkpoint)
        config = run.config
        if device is not None:
            config = dataclasses.replace(config, device=device)
        frames: list[Any] | None = None
        if video is not None:
            if not config.on_twin:
                raise ValueError(f"--video renders the twin; {config.device} is a robot")
            check_video_target(video)  # before the episodes, not after them
            frames = []
        env = LastInfo(make_env(config, render_mode="rgb_array" if video else None))
        try:
            first_seed = config.seed + EVAL_SEED_OFFSET if seed is None else seed
            mean, std, returns = evaluate(policy, env, episodes, first_seed, frames)
            figures = env.episode_figures()
            written = None
            if video is not None and frames:
                written = write_video(video, frames, env.metadata["render_fps"])
        finally:
            env.close()
    except (ValueError, OSError, DeviceError, VideoError) as error:
        raise click.ClickException(str(error).splitlines()[0]) from error
    for index, episode_return in enumerate(returns):
        shown = figures[index] if index < len(figures) else {}
        extra = "".join(
            f"  {EPISODE_FIGURES[key][0]} {value:.2f} {EPISODE_FIGURES[key][1]}"
            for key, value in shown.items()
        )
        click.echo(f"episode {index}: return {episode_return:9.2f}{extra}")
    solved_return = get_robot(config.robot).solved_return
    solved = solved_return is not None and mean >= solved_return
    click.echo(
        f"{config.robot} {config.algo}: mean return {mean:.1f} ± {std:.1f} over {episodes} "
        f"episodes{' (solved)' if solved else ''}"
    )
    for key, (name, unit) in EPISODE_FIGURES.items():
        values = [episode[key] for episode in figures if key in episode]
        if values:
            mean_value, spread = statistics.fmean(values), statistics.pstdev(values)
            click.echo(f"mean {name} {mean_value:.2f} ± {spread:.2f} {unit} per episode")
    if written is not None:
        click.echo(f"wrote {written}")
