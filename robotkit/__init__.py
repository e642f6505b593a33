"""robotkit: train real low-cost robots (and their MuJoCo twins) with R-TD3."""

from __future__ import annotations

import os
import sys

from robotkit._version import __version__

# Offscreen rendering on a headless Linux machine: EGL unless the user chose a backend.
# MuJoCo reads this when it is first imported, so it has to be set before that.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from robotkit.envs import register_envs

register_envs()

__all__ = ["__version__"]
