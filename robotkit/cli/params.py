"""Click parameter types the commands share."""

from __future__ import annotations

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
