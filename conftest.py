"""Repository-wide pytest setup that must happen before any test module imports MuJoCo."""

import os
import sys

# MuJoCo picks its OpenGL backend when it is first imported; headless Linux needs EGL.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")
