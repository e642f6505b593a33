"""Click parameter types and checks the commands share."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from robotkit.robots import get_robot, robot_names
from robotkit.targets import parse_task


class RobotName(click.ParamType):
    """One of the kit's robots, or a Gymnasium task as ``gym:<env id>`` (checked: the env
    must exist and have spaces robotkit can act in)."""

    name = "robot"

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "[" + "|".join((*robot_names(), "gym:ENV-ID")) + "]"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> str:
        text = str(value)
        if text in robot_names():
            return text
        if parse_task(text).is_gym:
            try:
                get_robot(text)
            except ValueError as error:
                self.fail(str(error), param, ctx)
            return text
        choices = ", ".join((*robot_names(), "gym:<env id>"))
        self.fail(f"{text!r} is not one of {choices}", param, ctx)


class SeedReplay(click.ParamType):
    """``--seed-replay``: an existing folder (a run, or a rollout's transitions),
    ``planner[:N]`` (the planner's episodes, played when the run starts) or ``none``."""

    name = "seed-replay"

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "DIR|planner[:N]|none"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> str:
        text = str(value)
        if text in ("none", "planner") or text.startswith("planner:"):
            return text  # a planner's count is checked with the rest of the config
        if not Path(text).is_dir():
            self.fail(
                f"{text!r} is not a folder (a run, or a rollout's --save-transitions), nor "
                "planner[:EPISODES] or none",
                param,
                ctx,
            )
        return text


def need_torch() -> None:
    """A one-line error where PyTorch, which the command needs, is not installed."""
    try:
        import torch  # noqa: F401
    except ImportError as error:
        raise click.ClickException(
            "training needs PyTorch: pip install 'robotkit[train]'"
        ) from error


def hidden_sizes(
    ctx: click.Context, param: click.Parameter, value: str | None
) -> tuple[int, ...] | None:
    """``--hidden 256,256`` as widths (a click callback)."""
    if value is None:
        return None
    try:
        return tuple(int(part) for part in value.split(","))
    except ValueError:
        raise click.BadParameter(
            f"expected comma-separated widths like 256,256, got {value!r}"
        ) from None


def grad_clip(ctx: click.Context, param: click.Parameter, value: str | None) -> float | None:
    """``--grad-clip 0.1`` or ``none`` (0: no clipping; a click callback)."""
    if value is None:
        return None
    if value.lower() in ("none", "off"):
        return 0.0
    try:
        return float(value)
    except ValueError:
        raise click.BadParameter(f"expected a number or 'none', got {value!r}") from None
