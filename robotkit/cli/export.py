"""``robotkit export`` (needs torch) and ``robotkit run`` (onnxruntime only, never torch).

Both live here because they are two ends of one file format; the torch import happens
inside ``export`` alone, so ``robotkit run`` works where torch is not installed.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import click


def _kib(size: int) -> str:
    return f"{size / 1024:.0f} KiB"


@click.command()
@click.argument("run_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    default=None,
    type=click.Path(path_type=Path),
    help="Where to write the policy: a .onnx file, or with --target firmware a folder "
    "(made if absent; an existing one gets the files replaced).",
)
@click.option(
    "--checkpoint",
    default="latest",
    show_default=True,
    help="'latest', 'best' (the best-evaluated policy) or a checkpoint folder (step_000010000).",
)
@click.option(
    "--ship",
    "ship_name",
    default=None,
    help="Instead of -o: put the policy into the kit as NAME (robotkit/policies/NAME, with "
    "its score over 10 twin episodes, its config and metrics); robotkit run NAME runs it.",
)
@click.option(
    "--quantize",
    type=click.Choice(["int8"]),
    default=None,
    help="Quantise the weights to int8 (onnxruntime dynamic quantisation); prints the "
    "action error it costs over a twin episode.",
)
@click.option(
    "--target",
    type=click.Choice(["onnx", "firmware"]),
    default="onnx",
    show_default=True,
    help="onnx: one .onnx file for robotkit run; firmware: -o names a folder that gets "
    "policy.rkp (the blob the board runs itself) and policy.json.",
)
@click.option(
    "--force",
    is_flag=True,
    help="Write the export even when int8 moves actions by more than 0.05 (of [-1, 1]) "
    "against float, or the ESP32-S2 estimate of a step exceeds the control period "
    "(firmware); it is then written with a warning.",
)
def export(
    run_dir: Path,
    output: Path | None,
    checkpoint: str,
    ship_name: str | None,
    quantize: str | None,
    target: str,
    force: bool,
) -> None:
    """Export the policy of the training run RUN_DIR to one ONNX file.

    The graph holds the observation normalisation, the frozen GRU encoder, the actor and
    the action scale; the recurrent state is an explicit input and output. The file is
    checked against the torch policy over one twin episode before it is written.
    """
    try:
        from robotkit.export import export_run
        from robotkit.export.onnx_export import int8_problem
    except ImportError as error:
        raise click.ClickException(
            f"robotkit export needs torch and onnx ({error}); pip install 'robotkit[train]'"
        ) from error
    if (output is None) == (ship_name is None):
        raise click.UsageError("give one of -o FILE or --ship NAME")
    if ship_name is not None:
        if target != "onnx":
            raise click.UsageError("--ship ships an ONNX policy; drop --target firmware")
        _ship(run_dir, ship_name, checkpoint)
        return
    assert output is not None
    if target == "firmware" and output.exists() and not output.is_dir():
        raise click.UsageError(f"--target firmware writes into a folder; {output} is a file")
    if target == "onnx" and output.is_dir():
        raise click.UsageError(f"-o names the .onnx file to write; {output} is a folder")
    if target == "firmware":
        _export_firmware(run_dir, output, checkpoint, quantize or "float32", force)
        return
    try:
        result = export_run(run_dir, output, checkpoint=checkpoint, quantize=quantize, force=force)
    except (ValueError, FileNotFoundError) as error:
        raise click.ClickException(str(error)) from error
    info = result.info
    state = ", ".join(info.state_names) or "no state"
    click.echo(
        f"wrote {result.path} ({_kib(result.size_bytes)}): {info.algo} policy for the "
        f"{info.robot}, observation {info.observation_dim}, {state}"
    )
    what = "Q-values" if info.discrete else "actions"
    click.echo(f"onnxruntime vs torch {what}: {result.parity.describe()}")
    if result.quantization_error is not None:
        click.echo(f"int8 vs float {what}: {result.quantization_error.describe()}")
        problem = int8_problem(result.quantization_error, info.discrete)
        if problem is not None:  # written only because --force was given
            click.echo(f"warning: {problem}; written because of --force", err=True)


def _export_firmware(
    run_dir: Path, folder: Path, checkpoint: str, weights: str, force: bool
) -> None:
    from robotkit.export.firmware import export_firmware_run

    try:
        written = export_firmware_run(run_dir, folder, checkpoint, weights, force=force)
    except (ValueError, FileNotFoundError) as error:
        raise click.ClickException(str(error)) from error
    card, check = written.card, written.check
    estimate = check.estimate
    where = "SRAM" if estimate.in_sram else "flash (streamed through the cache)"
    click.echo(
        f"wrote {written.blob_path} ({_kib(card.blob_bytes)}, {weights} weights "
        f"{_kib(card.weight_bytes)}) and {folder / 'policy.json'}: {card.algo} policy for the "
        f"{card.robot}"
    )
    if check.int8_error is not None:
        click.echo(f"int8 vs float32 on the board's runner: {check.int8_error.describe()}")
    click.echo(
        f"ESP32-S2 estimate: {card.macs_per_step:,} multiply-adds a step, weights in {where}, "
        f"about {estimate.total_ms:.1f} ms of the {check.control_period_ms:.0f} ms control "
        "period (docs/deployment.md)"
    )
    for problem in check.problems:  # written only because --force was given
        click.echo(f"warning: {problem}; written because of --force", err=True)


def _ship(run_dir: Path, name: str, checkpoint: str) -> None:
    from robotkit.export.ship import ship_run

    try:
        shipped = ship_run(run_dir, name, checkpoint=checkpoint)
    except (ValueError, FileNotFoundError) as error:
        raise click.ClickException(str(error)) from error
    click.echo(f"shipped {shipped.directory}: {shipped.summary()}")


@click.command()
@click.argument("policy")
@click.option(
    "--device",
    "devices",
    multiple=True,
    help="twin, twin://hardware, mqtt://host:port/id, serial://... [twin]; give several for "
    "a row per device (mean ± std, episodes ended upright, distance).",
)
@click.option("--episodes", default=3, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=0, show_default=True, type=int)
@click.option(
    "--robot", default=None, help="Refuse the policy unless it was exported for this robot."
)
@click.option(
    "--on-board",
    is_flag=True,
    help="Upload the blob (policy.rkp) to the --device (a board, or robotkit sim-device) and "
    "let the board run it in its own control tick; the host only starts the episodes and "
    "scores them.",
)
def run(
    policy: str,
    devices: tuple[str, ...],
    episodes: int,
    seed: int,
    robot: str | None,
    on_board: bool,
) -> None:
    """Run the exported POLICY (an .onnx file, a board blob policy.rkp stepped as the
    board's runner steps it, or the name of a policy shipped with the kit, such as
    pendulum-r-td3) on its robot and print each episode's return (with several --device,
    a row per device).

    Needs onnxruntime and numpy only. The robot and action mode come from the file. Also
    prints how long the policy took per step on this host (the control period is the
    budget). With --on-board the blob goes to the device and runs there instead.
    """
    import numpy as np

    from robotkit.cli.scores import DeviceScore, device_table
    from robotkit.devices import DeviceError
    from robotkit.envs import make_env
    from robotkit.robots import get_robot
    from robotkit.runtime import OnnxPolicy
    from robotkit.runtime.board import BoardPolicy

    devices = devices or ("twin",)
    if on_board and len(devices) > 1:
        raise click.ClickException("--on-board runs on one board: give one --device")
    step_ns: list[int] = []
    scores: list[DeviceScore] = []
    try:
        path = _policy_path(policy)
        agent: OnnxPolicy | BoardPolicy = (
            BoardPolicy(path) if path.suffix == ".rkp" else OnnxPolicy(path)
        )
        robot = robot or agent.info.robot
        agent.check_robot(robot)
        for device in devices:
            where = f"{device}, on board" if on_board else device
            click.echo(f"{agent.info.algo} policy for the {robot} ({path.name}) on {where}")
            if on_board:
                env = _on_board_env(path, robot, agent.info.discrete, device)
            else:
                env = make_env(robot, agent.info.discrete, device)
            try:
                played = _play(agent, env, get_robot(robot), episodes, seed, on_board, step_ns)
            finally:
                env.close()
            scores.append(DeviceScore(device, tuple(played)))
            returns = [episode.episode_return for episode in played]
            if len(returns) > 1:
                click.echo(
                    f"mean return over {len(returns)} episodes: {sum(returns) / len(returns):.2f}"
                )
    except (ValueError, FileNotFoundError, DeviceError) as error:
        raise click.ClickException(str(error)) from error
    if len(scores) > 1:
        for line in device_table(scores):
            click.echo(line)
    if on_board:
        return
    p50, p99 = np.percentile(np.array(step_ns) / 1e3, [50, 99])
    click.echo(f"policy step on this host: p50 {p50:.0f} µs, p99 {p99:.0f} µs")


def _play(
    agent: Any,
    env: Any,
    spec: Any,
    episodes: int,
    seed: int,
    on_board: bool,
    step_ns: list[int],
) -> list[Any]:
    """``episodes`` episodes of ``agent`` on ``env`` (the first reset seeded), each printed;
    their scores. The time of each of the policy's steps goes into ``step_ns``."""
    import numpy as np

    from robotkit.cli.scores import EpisodeScore, episode_score

    clock = time.perf_counter_ns
    # on board, the action sent each step only paces the host: the board's policy acts
    placeholder = 0 if agent.info.discrete else np.zeros(agent.info.action_dim, np.float32)
    played: list[EpisodeScore] = []
    for episode in range(episodes):
        observation, info = env.reset(seed=seed if episode == 0 else None)
        agent.reset()
        total, steps, done = 0.0, 0, False
        while not done:
            started = clock()
            action = placeholder if on_board else agent.act(observation)
            step_ns.append(clock() - started)
            observation, reward, terminated, truncated, info = env.step(action)
            total, steps = total + float(reward), steps + 1
            done = terminated or truncated
        played.append(episode_score(spec, total, observation, info))
        click.echo(
            f"episode {episode}: return {total:9.2f}  steps {steps}  "
            f"safety trips {info.get('episode_safety_trips', 0)}"
        )
    return played


def _on_board_env(path: Path, robot: str, discrete: bool, url: str) -> Any:
    """The env of ``robot`` on the device at ``url``, once the blob at ``path`` is on it and
    in control: uploaded, the stream period set to the policy's control period (the board
    steps it once per tick), MODE onboard."""
    from robotkit.devices import make_device
    from robotkit.devices.remote import RemoteDevice
    from robotkit.envs import make_env
    from robotkit.protocol import ControlMode
    from robotkit.robots import get_robot

    if path.suffix != ".rkp":
        raise ValueError("--on-board runs a board blob (policy.rkp): robotkit export RUN "
                         "--target firmware -o DIR writes one")  # fmt: skip
    spec = get_robot(robot)
    device = make_device(spec, url, discrete)
    if not isinstance(device, RemoteDevice):
        device.close()
        raise ValueError(f"--on-board needs a board or robotkit sim-device, not {url!r}")
    try:
        blob = path.read_bytes()
        started = time.perf_counter()
        click.echo(f"uploading {_kib(len(blob))} to the board", err=True)
        device.upload_policy(blob, progress=_upload_progress(started))
        device.configure(None, spec.control_period_s)
        device.set_mode(ControlMode.ONBOARD)
        seconds = time.perf_counter() - started
        click.echo(f"uploaded {_kib(len(blob))} in {seconds:.2f} s; the board runs the policy")
        return make_env(robot, discrete, device)  # type: ignore[arg-type]
    except BaseException:
        device.close()
        raise


UPLOAD_PROGRESS_INTERVAL_S = 2.0
"""How often an upload's progress line is printed (and once at the end)."""


def _upload_progress(started: float) -> Any:
    """``progress(sent, total)`` for ``upload_policy``: a line every few seconds, so a slow
    link shows it is moving and how fast."""
    last = [started]

    def show(sent: int, total: int) -> None:
        now = time.perf_counter()
        if now - last[0] < UPLOAD_PROGRESS_INTERVAL_S and sent < total:
            return
        last[0] = now
        rate = sent / max(now - started, 1e-9) / 1024
        click.echo(
            f"uploading: {_kib(sent)} of {_kib(total)} ({100 * sent / max(total, 1):.0f}%, "
            f"{rate:.0f} KiB/s)",
            err=True,
        )

    return show


def _policy_path(policy: str) -> Path:
    """The ONNX file of ``policy``: a path, or a shipped policy's name (checked, and its
    recorded score shown)."""
    from robotkit.runtime.shipped import load_shipped, shipped_names

    path = Path(policy)
    if path.is_file() or path.suffix in (".onnx", ".rkp") or "/" in policy:
        return path
    names = shipped_names()
    if policy not in names:
        known = ", ".join(names) or "none"
        raise FileNotFoundError(
            f"{policy!r} is neither a policy file nor a shipped policy ({known})"
        )
    shipped = load_shipped(policy)
    click.echo(shipped.summary())
    return shipped.onnx_path
