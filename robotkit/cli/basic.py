"""``robotkit envs`` and ``robotkit rollout``: see the twins move before training."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from robotkit.cli.params import RobotName
from robotkit.envs import ENV_IDS
from robotkit.robots import get_robot, robot_names
from robotkit.rollout import EpisodeResult, PlanningTime, RolloutPolicy, run_rollout
from robotkit.transitions import TransitionRecorder


@click.command()
def envs() -> None:
    """List the robots and their Gymnasium env ids."""
    for name in robot_names():
        ids = [env_id for env_id, (robot, _) in ENV_IDS.items() if robot == name]
        try:
            spec = get_robot(name)
        except ImportError:
            continue
        period_ms = spec.control_period_s * 1000
        click.echo(
            f"{name:10s} obs {spec.observation_dim}, actions {spec.action_dim}"
            f"{f' (or {len(spec.discrete_actions)} discrete)' if spec.discrete_actions else ''},"
            f" {period_ms:g} ms steps, {spec.max_episode_steps} steps/episode"
        )
        for env_id in ids:
            click.echo(f"    {env_id}")


@click.command()
@click.argument("robot", type=RobotName())
@click.option(
    "--policy",
    default="random",
    show_default=True,
    help="'random', 'zero', 'swing-up' (the pendulum's reference controller), 'mpc' (the "
    "pendulum's sampling planner), or a path to an exported policy.onnx.",
)
@click.option(
    "--model",
    default=None,
    help="--policy mpc: the twin it plans on (twin, twin://PRESET, twin://FITTED.toml); "
    "default the --device's twin, or the default twin for a board.",
)
@click.option(
    "--clairvoyant",
    is_flag=True,
    help="--policy mpc: plan on the twin's exact state, future latencies and the model it "
    "drew for the episode (a bound, twin devices only).",
)
@click.option("--episodes", default=3, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--discrete", is_flag=True, help="Use the robot's discrete action mode.")
@click.option(
    "--steps",
    "max_steps",
    type=click.IntRange(min=1),
    default=None,
    help="End each episode after this many steps (default: the robot's episode length).",
)
@click.option("--device", default="twin", show_default=True, help="twin, mqtt://..., serial://...")
@click.option(
    "--video",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write the first episode's frames: .mp4 or .gif (pip install 'robotkit[video]'), or "
    "a name ending in .png for a folder of PNG frames.",
)
@click.option(
    "--view",
    is_flag=True,
    help="Watch the episodes live in MuJoCo's viewer, in real time (twin only; needs a display).",
)
@click.option(
    "--save-transitions",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Write each episode's transitions into this (new or empty) folder, for "
    "'robotkit train --seed-replay FOLDER' to start its replay with.",
)
def rollout(
    robot: str,
    policy: str,
    model: str | None,
    clairvoyant: bool,
    episodes: int,
    seed: int,
    discrete: bool,
    max_steps: int | None,
    device: str,
    video: str | None,
    view: bool,
    save_transitions: Path | None,
) -> None:
    """Run a policy on ROBOT and print each episode's return and safety trips."""
    import gymnasium as gym

    from robotkit.devices.twin.plant import NoDisplayError
    from robotkit.video import VideoError, check_video_target

    try:
        if video is not None and view:
            raise ValueError("--view and --video: pick one (a video is rendered offscreen)")
        if video is not None:
            check_video_target(Path(video))  # before the episodes, not after them
        chosen = RolloutPolicy.parse(policy, model, clairvoyant)
        recorder = None
        if save_transitions is not None:
            meta = {"robot": robot, "device": device, "policy": policy, "seed": seed}
            meta["discrete"] = chosen.discrete_mode(discrete)
            recorder = TransitionRecorder(save_transitions, meta)
        results = []
        for result in run_rollout(
            robot, chosen, episodes, seed, discrete, device, video, max_steps, view, recorder
        ):
            results.append(result)
            click.echo(_episode_line(result, robot))
            if result.video is not None:
                click.echo(f"wrote {result.video}")
        _echo_summary(results, get_robot(robot).control_period_s)
        if recorder is not None:
            steps = sum(result.steps for result in results)
            click.echo(
                f"wrote {steps:,} transitions of {recorder.episodes} episodes to "
                f"{save_transitions} (robotkit train {robot} --seed-replay {save_transitions})"
            )
    except (ValueError, FileNotFoundError, VideoError, NoDisplayError, gym.error.Error) as error:
        raise click.ClickException(str(error)) from error


def _episode_line(result: EpisodeResult, robot: str) -> str:
    line = (
        f"episode {result.episode}: return {result.episode_return:9.2f}  "
        f"steps {result.steps}  safety trips {result.safety_trips}"
    )
    if robot == "pendulum":
        upright = "-" if result.upright_from is None else str(result.upright_from)
        line += f"  upright from {upright}"
    return line


def _echo_summary(results: list[EpisodeResult], period_s: float) -> None:
    if len(results) > 1:
        returns = [result.episode_return for result in results]
        click.echo(f"mean return {np.mean(returns):.1f} ± {np.std(returns):.1f}")
    planning = PlanningTime.of(results, period_s)
    if planning is not None:
        click.echo(planning.describe())
