"""The swing-up pendulum envs: ``robotkit/Pendulum-v0`` and ``robotkit/PendulumDiscrete-v0``."""

from __future__ import annotations

from typing import Any

from robotkit.devices import Device
from robotkit.envs.base import RENDER_MODES, RobotEnv, render_fps
from robotkit.robots.pendulum import PENDULUM


class PendulumEnv(RobotEnv):
    """Swing the pendulum up and balance it, with a servo-driven arm.

    ## Action space
    ``Box(-1, 1, (1,), float32)``: the servo position, leftmost to rightmost, through the
    MCU's exponential filter. Out-of-range values are clipped; NaN or a wrong shape raises.

    ## Observation space
    ``Box(6,)`` float32, laid out as ``robotkit.robots.pendulum`` documents:

    | index | name | unit |
    |---|---|---|
    | 0 | `pendulum_cos` | 1 |
    | 1 | `pendulum_sin` | 1 |
    | 2 | `pendulum_velocity` | rev/s |
    | 3 | `arm_angle` | rad |
    | 4 | `arm_velocity` | rad/s |
    | 5 | `servo_command` | 1 |

    ## Reward
    R = -θ² - 0.5·ω² (θ from upright in rad, ω in rev/s); ``info`` carries the terms
    ``reward_angle`` and ``reward_velocity`` and the safety bits raised on the step.

    ## Episode
    Each reset stops the servo for 2 s (the pendulum keeps its residual swing); 500 steps
    of 60 ms, then truncation. A return of -200 counts as solved.

    ## Arguments
    ``device``: ``"twin"`` (default), ``"twin://ideal"``, ``"twin://randomized"`` (new
    servo, pendulum, link and sensor figures drawn every episode; ``info["randomized"]``
    holds them), ``"mqtt://host:port/robot-id"``, ``"serial:///dev/ttyACM0"`` or a
    :class:`~robotkit.devices.Device`; twin options such as ``realism=TwinRealism(...)``
    pass through.
    """

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": render_fps(PENDULUM)}  # noqa: RUF012

    def __init__(
        self, device: str | Device = "twin", render_mode: str | None = None, **options: Any
    ) -> None:
        super().__init__(
            PENDULUM, discrete=False, device=device, render_mode=render_mode, **options
        )


class PendulumDiscreteEnv(RobotEnv):
    """The pendulum with the paper's five discrete actions.

    ``Discrete(5)``: 0 left fast, 1 left slow, 2 stop, 3 right slow, 4 right fast; each
    moves the servo command by a fixed amount per step (``PENDULUM.discrete_actions``),
    executed on the MCU. Everything else is as :class:`PendulumEnv`.
    """

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": render_fps(PENDULUM)}  # noqa: RUF012

    def __init__(
        self, device: str | Device = "twin", render_mode: str | None = None, **options: Any
    ) -> None:
        super().__init__(PENDULUM, discrete=True, device=device, render_mode=render_mode, **options)
