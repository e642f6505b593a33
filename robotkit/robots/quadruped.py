"""The quadruped: 8 hobby servos (hip and knee per leg), an IMU, walking along a heading.

Each leg swings fore and aft at the hip and bends at the knee (both in the sagittal plane),
the layout of the paper's robot and of most 8-servo hobby quadrupeds. The board reads every
servo's feedback potentiometer with its ADC, yaw, pitch and roll from the IMU's fusion, and
the robot's position from a position source (an optical-flow sensor or an external tracker
on hardware; the plant's ground truth in the twin). From these the MCU derives Δyaw and the
distance Δd travelled along the commanded heading. The heading is yaw 0: the MCU zeroes yaw
where the robot faces when an episode starts.

Observation (``QUADRUPED.observation_table()`` prints this table):

| index | name | unit | range | description |
|---|---|---|---|---|
| 0 | `front_left_hip` | rad | [-1.07, 2.07] | servo position (feedback pot), + = leg forward |
| 1 | `front_left_knee` | rad | [-2.57, 0.57] | servo position, - = shank folded back |
| 2 | `front_right_hip` | rad | [-1.07, 2.07] | as front_left_hip |
| 3 | `front_right_knee` | rad | [-2.57, 0.57] | as front_left_knee |
| 4 | `rear_left_hip` | rad | [-1.07, 2.07] | as front_left_hip |
| 5 | `rear_left_knee` | rad | [-2.57, 0.57] | as front_left_knee |
| 6 | `rear_right_hip` | rad | [-1.07, 2.07] | as front_left_hip |
| 7 | `rear_right_knee` | rad | [-2.57, 0.57] | as front_left_knee |
| 8 | `yaw` | rad | [-π, π] | heading relative to the commanded one, + = turned left |
| 9 | `pitch` | rad | [-π/2, π/2] | + = nose down (Z-Y-X Tait-Bryan angles) |
| 10 | `roll` | rad | [-π, π] | + = right side down |
| 11 | `yaw_delta` | rad | [-1, 1] | Δyaw since the previous observation (wrapped) |
| 12 | `distance_delta` | m | [-0.1, 0.1] | Δd: displacement since then along the heading |

Actions: 8 values in [-1, 1] in servo order; each maps linearly onto its servo's range
(``SERVO_HOME_RAD ± SERVO_ACTION_RANGE_RAD``, so 0 is the standing pose), then passes the
MCU's exponential filter and joint-limit clamp before the servo gets it.

Reward, a named choice (:data:`REWARDS`); Δd enters as ``forward_weight · Δd``:

| name | R | on a fall |
|---|---|---|
| ``paper`` | w·Δd + Δyaw − 0.1·yaw − 0.1·pitch − 0.1·roll (as printed in the paper) | 0 |
| ``magnitude`` | w·Δd − 0.1·(\\|Δyaw\\| + \\|yaw\\| + \\|pitch\\| + \\|roll\\|) (default) | −10 |

``magnitude`` is the default because the printed form rewards *signed* angles: holding yaw,
pitch and roll negative (turned right, nose up, left side down) or spinning left (Δyaw > 0)
earns reward at every step, so a policy can score by leaning and turning instead of
walking. The text says the reward "marginally penalizes differences from level
orientation", which only magnitudes do. The paper prints Δd without a unit;
``forward_weight`` = 100 reads it in centimetres, the scale at which the orientation terms
are marginal (walking 1 m per 500-step episode earns 100; a 0.1 rad lean all episode costs
5). A fall (tilt beyond 45° in pitch or roll) ends the episode; ``magnitude`` then
subtracts ``fall_penalty`` = 10 once (``reward_fall``), because its per-step terms are
never positive without forward motion: with nothing to lose at termination (the value of a
terminal state is 0), a flailing policy would learn that falling early pays. The paper
prints no such term (its robot's episodes just end), so ``paper`` keeps 0. Episodes last
500 steps of 50 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robotkit.robots.base import ObservationField, RewardBreakdown, RobotSpec

LEGS = ("front_left", "front_right", "rear_left", "rear_right")
"""Leg order everywhere: observation, action, MJCF joints and actuators, firmware channels."""

SERVO_NAMES = tuple(f"{leg}_{joint}" for leg in LEGS for joint in ("hip", "knee"))
"""The 8 servos, hip then knee per leg; also the MJCF joint and actuator names."""

HIP_HOME_RAD = 0.5
"""Standing pose: thigh swung 0.5 rad forward of vertical."""
KNEE_HOME_RAD = -1.0
"""Standing pose: shank folded 1.0 rad back from the thigh, so the foot is under the hip."""

SERVO_HOME_RAD = (HIP_HOME_RAD, KNEE_HOME_RAD) * 4
"""Joint angle of each servo at action 0 (the ``home`` keyframe): the calibrated centre."""

SERVO_ACTION_RANGE_RAD = (0.8,) * 8
"""Half-range of each servo that actions ±1 reach around its home angle (±46°)."""

SERVO_FEEDBACK_HALF_RAD = math.pi / 2
"""The feedback pot's ADC spans the servo's full ±90° travel around its home angle."""

JOINT_LOWER_RAD = tuple(h - r for h, r in zip(SERVO_HOME_RAD, SERVO_ACTION_RANGE_RAD, strict=True))
"""Lowest set point the MCU commands per servo (the bottom of the action range)."""

KNEE_STRAIGHT_STOP_RAD = -0.3
"""The knee never straightens past 0.3 rad of bend: a locked-straight leg cannot push off
and lands on its servo horn. Knee actions above ≈ +0.875 are clamped to this."""

JOINT_UPPER_RAD = tuple(
    min(h + r, KNEE_STRAIGHT_STOP_RAD) if name.endswith("knee") else h + r
    for name, h, r in zip(SERVO_NAMES, SERVO_HOME_RAD, SERVO_ACTION_RANGE_RAD, strict=True)
)
"""Highest set point the MCU commands per servo (knees stop short of straight)."""

TILT_LIMIT_RAD = math.pi / 4
"""Pitch or roll beyond 45°: the robot has fallen (TILT), the episode ends."""

BATTERY_CUTOFF_V = 6.4
"""2S LiPo at 3.2 V per cell: below this the servos go limp (LOW_BATTERY)."""

BATTERY_NOMINAL_V = 7.4
"""2S LiPo nominal voltage."""

MAX_YAW_DELTA_RAD = 1.0
MAX_DISTANCE_DELTA_M = 0.1
"""Reported Δyaw and Δd are clipped to these (per 50 ms step: 20 rad/s, 2 m/s)."""


def _servo_fields() -> tuple[ObservationField, ...]:
    fields = []
    for name, home in zip(SERVO_NAMES, SERVO_HOME_RAD, strict=True):
        meaning = "+ = leg forward" if name.endswith("hip") else "- = shank folded back"
        fields.append(
            ObservationField(
                name,
                "rad",
                home - SERVO_FEEDBACK_HALF_RAD,
                home + SERVO_FEEDBACK_HALF_RAD,
                f"servo position (feedback pot), {meaning}",
            )
        )
    return tuple(fields)


def _reward_paper(
    distance: float, yaw_delta: float, yaw: float, pitch: float, roll: float, w: float, k: float
) -> dict[str, float]:
    return {
        "reward_forward": w * distance,
        "reward_turn": yaw_delta,
        "reward_yaw": -k * yaw,
        "reward_pitch": -k * pitch,
        "reward_roll": -k * roll,
    }


def _reward_magnitude(
    distance: float, yaw_delta: float, yaw: float, pitch: float, roll: float, w: float, k: float
) -> dict[str, float]:
    return {
        "reward_forward": w * distance,
        "reward_turn": -k * abs(yaw_delta),
        "reward_yaw": -k * abs(yaw),
        "reward_pitch": -k * abs(pitch),
        "reward_roll": -k * abs(roll),
    }


REWARDS = {"paper": _reward_paper, "magnitude": _reward_magnitude}
"""Reward forms by name; each returns its named terms, which sum to the reward."""

FALL_PENALTIES = {"paper": 0.0, "magnitude": 10.0}
"""Default one-off penalty on the step a fall (TILT) ends the episode, per reward form."""

DEFAULT_REWARD = "magnitude"


@dataclass(frozen=True)
class QuadrupedSpec(RobotSpec):
    """The quadruped's spaces and task; ``reward_name`` picks a form from :data:`REWARDS`."""

    reward_name: str = DEFAULT_REWARD
    """``magnitude`` (default) or ``paper``; see the module docstring."""
    forward_weight: float = 100.0
    """Reward per metre of Δd (100: Δd counted in cm)."""
    orientation_weight: float = 0.1
    """Weight of the yaw, pitch, roll and Δyaw terms (the paper's 0.1)."""
    fall_penalty: float | None = None
    """Subtracted on the step a fall ends the episode; None: the form's default
    (:data:`FALL_PENALTIES`: paper 0, magnitude 10)."""

    @property
    def fall_term(self) -> float:
        """The ``reward_fall`` term of a step that ends in a fall (≤ 0)."""
        penalty = (
            FALL_PENALTIES[self.reward_name] if self.fall_penalty is None else self.fall_penalty
        )
        return -penalty

    def __post_init__(self) -> None:
        if self.reward_name not in REWARDS:
            raise ValueError(
                f"unknown quadruped reward {self.reward_name!r}; choose one of {', '.join(REWARDS)}"
            )

    def reward(self, observation: np.ndarray, previous: np.ndarray | None) -> RewardBreakdown:
        terms = REWARDS[self.reward_name](
            float(observation[12]),
            float(observation[11]),
            float(observation[8]),
            float(observation[9]),
            float(observation[10]),
            self.forward_weight,
            self.orientation_weight,
        )
        return RewardBreakdown(total=sum(terms.values()), terms=terms)


QUADRUPED = QuadrupedSpec(
    name="quadruped",
    observation_fields=(
        *_servo_fields(),
        ObservationField(
            "yaw", "rad", -math.pi, math.pi, "heading relative to the commanded one, + = left"
        ),
        ObservationField(
            "pitch", "rad", -math.pi / 2, math.pi / 2, "+ = nose down (Z-Y-X Tait-Bryan)"
        ),
        ObservationField("roll", "rad", -math.pi, math.pi, "+ = right side down"),
        ObservationField(
            "yaw_delta",
            "rad",
            -MAX_YAW_DELTA_RAD,
            MAX_YAW_DELTA_RAD,
            "Δyaw since the previous observation (wrapped)",
        ),
        ObservationField(
            "distance_delta",
            "m",
            -MAX_DISTANCE_DELTA_M,
            MAX_DISTANCE_DELTA_M,
            "Δd: displacement since the previous observation along the commanded heading",
        ),
    ),
    action_names=SERVO_NAMES,
    discrete_actions=(),
    control_period_s=0.05,
    max_episode_steps=500,
    solved_return=None,
)
"""The quadruped with the default reward; ``dataclasses.replace`` picks another."""
