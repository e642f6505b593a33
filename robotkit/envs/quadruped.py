"""The quadruped env: ``robotkit/Quadruped-v0``."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, SupportsFloat

import numpy as np

from robotkit.devices import Device, Reading
from robotkit.envs.base import RENDER_MODES, RobotEnv, render_fps
from robotkit.mcu.core import SafetyFlag
from robotkit.robots.quadruped import DEFAULT_REWARD, QUADRUPED


class QuadrupedEnv(RobotEnv):
    """Walk an 8-servo quadruped along the heading it faced at the episode's start (yaw 0).

    ## Action space
    ``Box(-1, 1, (8,), float32)``, one value per servo in the order below. Each maps
    linearly onto its servo's range, home angle ± 0.8 rad (0 is the standing pose), and
    passes the MCU's exponential filter and joint-limit clamp (knees never straighten past
    -0.3 rad; a clamp raises ``JOINT_LIMIT``). Out-of-range values are clipped; NaN or a
    wrong shape raises ``ValueError``.

    | index | servo | home (rad) | range (rad) |
    |---|---|---|---|
    | 0 | `front_left_hip` | 0.5 | [-0.3, 1.3] |
    | 1 | `front_left_knee` | -1.0 | [-1.8, -0.3] |
    | 2 | `front_right_hip` | 0.5 | [-0.3, 1.3] |
    | 3 | `front_right_knee` | -1.0 | [-1.8, -0.3] |
    | 4 | `rear_left_hip` | 0.5 | [-0.3, 1.3] |
    | 5 | `rear_left_knee` | -1.0 | [-1.8, -0.3] |
    | 6 | `rear_right_hip` | 0.5 | [-0.3, 1.3] |
    | 7 | `rear_right_knee` | -1.0 | [-1.8, -0.3] |

    ## Observation space
    ``Box(13,)`` float32, the paper's observation (``robotkit.robots.quadruped`` documents
    the ranges):

    | index | name | unit | meaning |
    |---|---|---|---|
    | 0-7 | servo positions | rad | measured joint angles, in action order |
    | 8 | `yaw` | rad | heading error from the commanded heading, + = turned left |
    | 9 | `pitch` | rad | + = nose down |
    | 10 | `roll` | rad | + = right side down |
    | 11 | `yaw_delta` | rad | Δyaw since the previous step |
    | 12 | `distance_delta` | m | Δd along the commanded heading since the previous step |

    ## Reward
    Chosen by ``reward``, with Δd in metres weighted by ``forward_weight``:

    | ``reward`` | R |
    |---|---|
    | ``"magnitude"`` (default) | w·Δd − k·(\\|Δyaw\\| + \\|yaw\\| + \\|pitch\\| + \\|roll\\|) |
    | ``"paper"`` | w·Δd + Δyaw − k·yaw − k·pitch − k·roll, as printed |

    k = ``orientation_weight`` (0.1). On the step a fall ends the episode, ``reward_fall``
    = −``fall_penalty`` is added (default: 10 for ``magnitude``, 0 for ``paper``, which
    prints none): without it a policy with nothing but penalties to collect learns that
    falling early pays. The default penalises magnitudes because the printed
    form pays for leaning nose-up or to the left, turning right and spinning left, which a
    policy learns instead of walking; the paper's text ("marginally penalizes differences
    from level orientation") describes magnitudes. ``forward_weight`` = 100 counts Δd in
    centimetres (the paper gives no unit), so walking 1 m per episode earns 100 while a
    0.1 rad lean held all episode costs 5. ``info`` carries each term (``reward_forward``,
    ``reward_turn``, ``reward_yaw``, ``reward_pitch``, ``reward_roll``, ``reward_fall``),
    the distance walked so far this episode (``episode_distance_m``, the sum of Δd) and
    the safety bits.

    ## Episode
    Each reset stands the robot up if it fell (twin), holds the standing pose for 2 s, and
    zeroes yaw and distance. 500 steps of 50 ms (25 s), then truncation. Pitch or roll
    beyond 45° raises ``TILT``: the servos go to the safe pose and the episode terminates.

    ## Arguments
    ``device``: ``"twin"`` (default), ``"twin://ideal"``, ``"twin://randomized"`` (servo
    torques, link masses, foot friction and IMU bias drawn every episode;
    ``info["randomized"]`` holds them), ``"mqtt://host:port/robot-id"``,
    ``"serial:///dev/ttyACM0"`` or a :class:`~robotkit.devices.Device`. ``reward``,
    ``forward_weight``, ``orientation_weight``, ``fall_penalty`` as above. Twin options
    pass through: ``realism=TwinRealism(...)`` (IMU noise and drift, latency), ``mcu_config=
    QuadrupedMcuConfig(...)`` (filter, limits, tilt and battery cut-off),
    ``battery_voltage_v``, ``start_noise_rad``, ``camera``.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012
        "render_modes": RENDER_MODES,
        "render_fps": render_fps(QUADRUPED),
    }

    def __init__(
        self,
        device: str | Device = "twin",
        render_mode: str | None = None,
        reward: str = DEFAULT_REWARD,
        forward_weight: float = QUADRUPED.forward_weight,
        orientation_weight: float = QUADRUPED.orientation_weight,
        fall_penalty: float | None = None,
        **options: Any,
    ) -> None:
        spec = replace(
            QUADRUPED,
            reward_name=reward,
            forward_weight=forward_weight,
            orientation_weight=orientation_weight,
            fall_penalty=fall_penalty,
        )
        super().__init__(
            spec,
            discrete=False,
            device=device,
            render_mode=render_mode,
            terminal_safety=SafetyFlag.TILT,
            **options,
        )
        self._distance_index = spec.field_index("distance_delta")
        self._fall_term = spec.fall_term
        self._episode_distance = 0.0

    def _info(self, reading: Reading, terms: dict[str, float]) -> dict[str, Any]:
        return {**super()._info(reading, terms), "episode_distance_m": self._episode_distance}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self._episode_distance = 0.0
        return super().reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = super().step(action)
        # terminated means a fall: TILT is the env's only terminal safety bit
        info["reward_fall"] = self._fall_term if terminated else 0.0
        self._episode_distance += float(observation[self._distance_index])
        info["episode_distance_m"] = self._episode_distance
        return observation, float(reward) + info["reward_fall"], terminated, truncated, info
