"""``robotkit eval``: a run's policy without exploration, on its device or on several side
by side; a thin shell over ``robotkit.train.episodes``."""

from __future__ import annotations

import dataclasses
import statistics
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from robotkit.cli.params import need_torch
from robotkit.errors import first_line
from robotkit.robots import get_robot

if TYPE_CHECKING:  # torch and the trainer load only when a command runs
    from robotkit.agents.policy import TorchPolicy
    from robotkit.cli.scores import DeviceScore
    from robotkit.train.config import TrainConfig


def score_on_device(
    config: TrainConfig, policy: TorchPolicy, device: str, episodes: int, first_seed: int
) -> DeviceScore:
    """``episodes`` episodes of a run's ``policy`` (no exploration) on ``device``, the first
    reset seeded ``first_seed``, the others chained, as the run's evaluations are."""
    from robotkit.cli.scores import DeviceScore, episode_score
    from robotkit.train.episode_info import LastInfo
    from robotkit.train.episodes import evaluate, make_env

    spec = get_robot(config.robot)
    env = LastInfo(make_env(dataclasses.replace(config, device=device)))
    try:
        _, _, returns = evaluate(policy, env, episodes, first_seed)
        ends = env.episodes()
    finally:
        env.close()
    return DeviceScore(
        device,
        tuple(
            episode_score(spec, episode_return, observation, info)
            for episode_return, (observation, info) in zip(returns, ends, strict=True)
        ),
    )


def _evaluate_on_devices(
    run_dir: Path, episodes: int, checkpoint: str, seed: int | None, devices: tuple[str, ...]
) -> None:
    """``eval`` with several devices: each device's episodes, then the table."""
    from robotkit.cli.scores import device_table
    from robotkit.devices import DeviceError
    from robotkit.train.episodes import EVAL_SEED_OFFSET
    from robotkit.train.rundir import RunDir

    scores = []
    try:
        run = RunDir.open(run_dir)
        policy = run.load_policy(checkpoint)
        first_seed = run.config.seed + EVAL_SEED_OFFSET if seed is None else seed
        for device in devices:
            score = score_on_device(run.config, policy, device, episodes, first_seed)
            scores.append(score)
            click.echo(f"{device}: mean return {score.cells()[1]} over {episodes} episodes")
    except (ValueError, OSError, DeviceError) as error:
        raise click.ClickException(first_line(error)) from error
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
    need_torch()
    if len(devices) > 1:
        if video is not None:
            raise click.ClickException("--video records one device: give one --device")
        _evaluate_on_devices(run_dir, episodes, checkpoint, seed, devices)
        return
    device = devices[0] if devices else None
    from robotkit.devices import DeviceError
    from robotkit.train.episode_info import EPISODE_FIGURES, LastInfo
    from robotkit.train.episodes import EVAL_SEED_OFFSET, evaluate, make_env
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
        raise click.ClickException(first_line(error)) from error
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
