"""The swing-up pendulum: one hobby servo turns an arm, an encoder reads a free pendulum.

This is a rotary (Furuta) pendulum: the servo turns a 0.45 m arm in the horizontal plane,
and a 10-bit absolute encoder at its end reads a pendulum swinging in the plane normal to
the arm. The MCU reads both angles and derives their velocities over measured time.

Observation (``PENDULUM.observation_table()`` prints this table):

| index | name | unit | range | description |
|---|---|---|---|---|
| 0 | `pendulum_cos` | 1 | [-1, 1] | cos θ, θ the pendulum angle from upright |
| 1 | `pendulum_sin` | 1 | [-1, 1] | sin θ |
| 2 | `pendulum_velocity` | rev/s | [-10, 10] | dθ/dt from successive encoder readings |
| 3 | `arm_angle` | rad | [-π/2, π/2] | servo angle, 0 = centre, + = right |
| 4 | `arm_velocity` | rad/s | [-20, 20] | d(arm)/dt from successive readings |
| 5 | `servo_command` | 1 | [-1, 1] | the filtered servo command the MCU applies |

Actions: continuous, one value in [-1, 1] (leftmost to rightmost servo position, passed
through the MCU's exponential filter); or discrete, the paper's five actions (left fast,
left slow, stop, right slow, right fast) that move the servo command by a fixed amount per
control step.

Reward: R = -θ² - 0.5·ω², θ from upright in rad, ω in rev/s. Upright at rest gives 0.
Episodes last 500 steps; a return of -200 counts as solved (the paper).
"""

from __future__ import annotations

import math

import numpy as np

from robotkit.robots.base import DiscreteAction, ObservationField, RewardBreakdown, RobotSpec

ARM_RANGE_RAD = math.pi / 2
"""Half the servo's travel: an HS-488HB-class servo turns about ±90°."""

ARM_SOFT_LIMIT = 0.9
"""Fraction of the arm's range at which the safety loop halts the servo (end positions)."""

SPIN_LIMIT_REV_S = 2.0
"""The safety loop halts the servo while the pendulum spins at this rate or faster."""

ARM_TYPICAL_SPEED_RAD_S = 5.0
"""The arm's speed in operation stays within about this (random actions through the MCU's
filter: std 1.6 rad/s, peaks near 5); its ±20 rad/s bound is the ADC's derivable range."""

ENCODER_COUNTS = 1024
"""The pendulum encoder is a 10-bit absolute encoder."""


UPRIGHT_RAD = 0.3
"""|θ| below this counts as upright: where the kit's LQR balances (``robotkit.control``)."""


class PendulumSpec(RobotSpec):
    """Reward of the paper: R = -θ² - 0.5·ω²."""

    def upright(self, observation: np.ndarray) -> bool | None:
        return abs(pendulum_angle(observation)) < UPRIGHT_RAD

    def reward(self, observation: np.ndarray, previous: np.ndarray | None) -> RewardBreakdown:
        theta = pendulum_angle(observation)
        omega = float(observation[2])
        angle_term = -(theta**2)
        velocity_term = -0.5 * omega**2
        return RewardBreakdown(
            total=angle_term + velocity_term,
            terms={"reward_angle": angle_term, "reward_velocity": velocity_term},
        )


def pendulum_angle(observation: np.ndarray) -> float:
    """θ from upright in rad, in (-π, π], recovered from the (cos, sin) pair."""
    return math.atan2(float(observation[1]), float(observation[0]))


PENDULUM = PendulumSpec(
    name="pendulum",
    observation_fields=(
        ObservationField(
            "pendulum_cos", "1", -1.0, 1.0, "cos θ, θ the pendulum angle from upright"
        ),
        ObservationField("pendulum_sin", "1", -1.0, 1.0, "sin θ"),
        ObservationField(
            "pendulum_velocity",
            "rev/s",
            -10.0,
            10.0,
            "dθ/dt from successive encoder readings",
            typical=SPIN_LIMIT_REV_S,
        ),
        ObservationField(
            "arm_angle", "rad", -ARM_RANGE_RAD, ARM_RANGE_RAD, "servo angle, 0 = centre, + = right"
        ),
        ObservationField(
            "arm_velocity",
            "rad/s",
            -20.0,
            20.0,
            "d(arm)/dt from successive readings",
            typical=ARM_TYPICAL_SPEED_RAD_S,
        ),
        ObservationField("servo_command", "1", -1.0, 1.0, "the filtered servo command applied"),
    ),
    action_names=("servo_position",),
    # Steps of ±0.5 / ±0.1: the discrete planner swings up 2.5 times cheaper with them than
    # with the first table's ±0.2 / ±0.05 (−392.8 against −975.1, 5 episodes from seed 100;
    # ±0.8 / ±0.2 are too coarse to balance, −1,306.7): bench/README_train.md, issue #26.
    # The host sends this table to the board (ACTION_TABLE) before any discrete action.
    discrete_actions=(
        DiscreteAction("left fast", -0.5),
        DiscreteAction("left slow", -0.1),
        DiscreteAction("stop", 0.0),
        DiscreteAction("right slow", 0.1),
        DiscreteAction("right fast", 0.5),
    ),
    control_period_s=0.06,
    max_episode_steps=500,
    solved_return=-200.0,
)
