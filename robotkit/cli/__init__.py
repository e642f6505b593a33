"""The ``robotkit`` command line: a thin shell over the library.

Subcommands live in their own modules and are imported only when run, so ``robotkit
envs`` never pays for importing torch.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any

import click

from robotkit._version import __version__

# command name -> "module:attribute" of a click command
COMMANDS: dict[str, str] = {
    "envs": "robotkit.cli.basic:envs",
    "rollout": "robotkit.cli.basic:rollout",
    "train": "robotkit.cli.train:train",
    "plot": "robotkit.cli.curves:plot",
    "report": "robotkit.cli.curves:report",
    "sweep": "robotkit.cli.sweep:sweep",
    "tune": "robotkit.cli.tune:tune",
    "encoder-memory": "robotkit.cli.memory:encoder_memory",
    "eval": "robotkit.cli.evaluate:evaluate_run",
    "export": "robotkit.cli.export:export",
    "run": "robotkit.cli.export:run",
    "sim-device": "robotkit.cli.device:sim_device",
    "calibrate": "robotkit.cli.device:calibrate",
    "check": "robotkit.cli.bringup:check",
    "identify": "robotkit.cli.bringup:identify",
    "flash": "robotkit.cli.firmware:flash",
    "bench": "robotkit.cli.bench:bench",
    "bom": "robotkit.cli.bom:bom",
    "broker": "robotkit.cli.broker:broker",
}


def _available(name: str) -> bool:
    module_name = COMMANDS[name].split(":")[0]
    return importlib.util.find_spec(module_name) is not None


class LazyGroup(click.Group):
    """A group whose subcommands are imported on use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name in COMMANDS if _available(name))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS or not _available(cmd_name):
            return None
        module_name, attribute = COMMANDS[cmd_name].split(":")
        command: click.Command = getattr(importlib.import_module(module_name), attribute)
        return command


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="robotkit")
def main() -> None:
    """robotkit: train low-cost robots and their MuJoCo twins with R-TD3."""


def run_cli(*args: Any) -> None:  # pragma: no cover - convenience for python -m
    main(*args)
