"""One Gymnasium env for every robot and every device: spaces and reward from the spec."""

from __future__ import annotations

import time
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from robotkit.devices import Device, Reading, make_device
from robotkit.devices.twin.plant import check_display
from robotkit.mcu.core import SafetyFlag
from robotkit.robots.base import RobotSpec

TRIP_FLAGS = int(~SafetyFlag.SERVO_STOP & SafetyFlag(0x7F))
"""Safety bits that count as trips (the planned pause between episodes does not)."""


def safety_names(flags: int) -> list[str]:
    """Names of the safety bits set in ``flags``."""
    if not flags:
        return []
    return [flag.name or "" for flag in SafetyFlag if flag and flags & flag]


RENDER_MODES = ["human", "rgb_array"]
"""``human``: MuJoCo's viewer window, drawn at each reset and step and paced to real time (a
twin runs faster than its robot); ``rgb_array``: ``render()`` returns the frame."""


def render_fps(spec: RobotSpec) -> int:
    """Frames per second of a robot's rendering: one frame per control period."""
    return round(1.0 / spec.control_period_s)


class RobotEnv(gym.Env[np.ndarray, Any]):
    """A robot behind the device interface; subclasses only pick the spec and action mode."""

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 16}  # noqa: RUF012

    def __init__(
        self,
        spec: RobotSpec,
        discrete: bool = False,
        device: str | Device = "twin",
        render_mode: str | None = None,
        terminal_safety: SafetyFlag = SafetyFlag.NONE,
        **device_options: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        if discrete and not spec.discrete_actions:
            raise ValueError(f"{spec.name} has no discrete actions")
        self.robot = spec
        self.discrete = discrete
        self.render_mode = render_mode
        self.terminal_safety = terminal_safety
        self._terminal_mask = int(terminal_safety)
        if self.metadata["render_fps"] != render_fps(spec):
            raise ValueError(
                f"{type(self).__name__}.metadata says {self.metadata['render_fps']} fps, its "
                f"robot's control period {render_fps(spec)}"
            )
        self._observation_low = spec.observation_low
        self._observation_high = spec.observation_high
        self.observation_space = gym.spaces.Box(
            self._observation_low, self._observation_high, dtype=np.float32
        )
        self.action_space: gym.spaces.Space[Any]
        if discrete:
            self.action_space = gym.spaces.Discrete(len(spec.discrete_actions))
        else:
            ones = np.ones(spec.action_dim, dtype=np.float32)
            self.action_space = gym.spaces.Box(-ones, ones, dtype=np.float32)
        if render_mode == "human":
            check_display()  # before a device is opened
        if isinstance(device, str):
            self.device = make_device(spec, device, discrete=discrete, **device_options)
        else:
            self.device = device
        if render_mode is not None and not hasattr(self.device, "render"):
            self.device.close()
            raise gym.error.Error(f"render_mode={render_mode!r}: only twins render, not a robot")
        self._next_frame_s = 0.0
        self._previous: np.ndarray | None = None
        self._episode_trips = 0
        self._episode_steps = 0
        self._randomized: dict[str, float] | None = None

    def _observation(self, reading: Reading) -> np.ndarray:
        clipped: np.ndarray = np.minimum(
            np.maximum(reading.observation, self._observation_low), self._observation_high
        )
        return clipped.astype(np.float32, copy=False)

    def _checked_action(self, action: Any) -> Any:
        if self.discrete:
            value = np.asarray(action)
            if value.shape not in ((), (1,)) or not np.issubdtype(value.dtype, np.integer):
                raise ValueError(
                    f"discrete action must be one integer in 0..{self.action_space.n - 1}, "  # type: ignore[attr-defined]
                    f"got {action!r}"
                )
            index = int(value.reshape(()))
            if not self.action_space.contains(index):
                raise ValueError(f"discrete action {index} outside 0..{self.action_space.n - 1}")  # type: ignore[attr-defined]
            return index
        value = np.asarray(action, dtype=np.float32)
        expected = self.action_space.shape
        if value.shape != expected:
            raise ValueError(f"action must have shape {expected}, got shape {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"action must be finite, got {value}")
        return np.minimum(np.maximum(value, -1.0), 1.0)  # np.clip's wrapper costs more

    def _info(self, reading: Reading, terms: dict[str, float]) -> dict[str, Any]:
        """The step's ``info``. On a randomised twin (``twin://randomized``, a realism file's
        ``[randomize]``) ``info["randomized"]`` holds the episode's draws, at the reset and
        every step (key -> value as drawn, ``TwinBase.randomized``)."""
        flags = int(reading.safety)  # plain int: IntFlag arithmetic is slow on the hot path
        trip = bool(flags & TRIP_FLAGS)
        self._episode_trips += trip
        info = {
            **terms,
            "safety_flags": flags,
            "safety": safety_names(flags),
            "safety_trip": trip,
            "episode_safety_trips": self._episode_trips,
            "device_time_us": reading.device_time_us,
            **reading.timing,
        }
        if self._randomized is not None:  # a copy: Gymnasium wants no info to share objects
            info["randomized"] = dict(self._randomized)
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        reading = self.device.reset(seed=seed)
        self._episode_trips = 0
        self._episode_steps = 0
        # a randomised twin's draws for this episode (TwinBase.randomized), for the logs
        draws = getattr(self.device, "randomized", None)
        self._randomized = dict(draws) if draws else None
        observation = self._observation(reading)
        self._previous = observation
        if self.render_mode == "human":
            self.render()
        return observation, self._info(reading, {})

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._previous is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        reading = self.device.step(self._checked_action(action))
        observation = self._observation(reading)
        reward = self.robot.reward(observation, self._previous)
        self._previous = observation
        terminated = bool(int(reading.safety) & self._terminal_mask)
        self._episode_steps += 1
        truncated = self._episode_steps >= self.robot.max_episode_steps and not terminated
        info = self._info(reading, dict(reward.terms))
        if self.render_mode == "human":
            self.render()
        return observation, reward.total, terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        if self.render_mode == "human":
            self._show_in_real_time()
            return None
        if self.render_mode != "rgb_array":
            return None
        render = getattr(self.device, "render", None)
        if render is None:
            raise gym.error.Error("this device cannot render (only twins can)")
        frame: np.ndarray = render()
        return frame

    def _show_in_real_time(self) -> None:
        """Draw the viewer, then wait out the rest of the control period."""
        self.device.show()  # type: ignore[attr-defined]
        now = time.perf_counter()
        if self._next_frame_s > now:
            time.sleep(self._next_frame_s - now)
        self._next_frame_s = max(now, self._next_frame_s) + self.robot.control_period_s

    def close(self) -> None:
        self.device.close()
        super().close()
