"""The pendulum's virtual MCU: filter, derivation, safety loop, discrete actions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotkit.devices.twin.pendulum import PendulumTwin
from robotkit.mcu import ExponentialFilter, PendulumMcu, PendulumMcuConfig, SafetyFlag
from robotkit.robots.pendulum import ARM_SOFT_LIMIT

MID_ARM = 2048


def test_filter_step_response_is_exponential() -> None:
    smoothing = ExponentialFilter(alpha=0.25)
    response = [smoothing.update(1.0) for _ in range(10)]
    expected = [1.0 - 0.75 ** (k + 1) for k in range(10)]
    np.testing.assert_allclose(response, expected, rtol=1e-12)


def test_filter_rejects_bad_alpha() -> None:
    for alpha in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="alpha"):
            ExponentialFilter(alpha)


def test_mcu_filters_actions_towards_the_command() -> None:
    mcu = PendulumMcu(PendulumMcuConfig(filter_alpha=0.5))
    set_points = [mcu.on_action(0.8, now_us=1000 * k) for k in range(4)]
    assert set_points == pytest.approx([0.4, 0.6, 0.7, 0.75])


def test_safety_halts_at_the_arm_end_position() -> None:
    mcu = PendulumMcu(PendulumMcuConfig(filter_alpha=1.0))
    set_point = mcu.on_action(1.0, now_us=0)
    assert set_point == pytest.approx(ARM_SOFT_LIMIT)
    tick = mcu.tick(1000, encoder=512, arm=MID_ARM)
    assert SafetyFlag.ARM_LIMIT in tick.safety
    assert tick.servo_command == pytest.approx(ARM_SOFT_LIMIT)


def test_safety_halts_while_the_pendulum_spins_fast() -> None:
    mcu = PendulumMcu(PendulumMcuConfig(filter_alpha=1.0))
    mcu.tick(0, encoder=0, arm=MID_ARM)
    # 0.25 rev in 100 ms = 2.5 rev/s
    tick = mcu.tick(100_000, encoder=256, arm=MID_ARM)
    assert SafetyFlag.SPIN in tick.safety
    assert tick.observation[2] == pytest.approx(2.5)
    halted = tick.servo_command
    assert mcu.on_action(-0.7, now_us=101_000) == halted  # the action is ignored
    # once the spin drops below 2 rev/s, actions apply again
    slow = mcu.tick(200_000, encoder=256 + 10, arm=MID_ARM)
    assert SafetyFlag.SPIN not in slow.safety
    assert mcu.on_action(-0.7, now_us=201_000) == pytest.approx(-0.7)


def test_spin_at_exactly_two_rev_per_second_halts() -> None:
    mcu = PendulumMcu()
    mcu.tick(0, encoder=0, arm=MID_ARM)
    assert SafetyFlag.SPIN in mcu.tick(125_000, encoder=256, arm=MID_ARM).safety


def test_velocity_derivation_handles_encoder_wrap_around() -> None:
    mcu = PendulumMcu()
    mcu.tick(0, encoder=1020, arm=MID_ARM)
    tick = mcu.tick(50_000, encoder=4, arm=MID_ARM)  # +8 counts across the wrap
    assert tick.observation[2] == pytest.approx(8 / 1024 / 0.05)
    back = mcu.tick(100_000, encoder=1020, arm=MID_ARM)
    assert back.observation[2] == pytest.approx(-8 / 1024 / 0.05)


def test_watchdog_holds_the_servo_when_actions_stop() -> None:
    mcu = PendulumMcu(PendulumMcuConfig(watchdog_timeout_us=100_000))
    mcu.on_action(0.3, now_us=0)
    assert SafetyFlag.WATCHDOG not in mcu.tick(50_000, encoder=0, arm=MID_ARM).safety
    tick = mcu.tick(200_000, encoder=0, arm=MID_ARM)
    assert SafetyFlag.WATCHDOG in tick.safety
    assert tick.servo_command == pytest.approx(0.0, abs=1e-3)  # held where the arm is


def test_discrete_actions_move_the_command_by_their_table_step() -> None:
    mcu = PendulumMcu(PendulumMcuConfig(filter_alpha=1.0))
    assert mcu.on_discrete_action(4, now_us=0) == pytest.approx(0.5)  # right fast
    assert mcu.on_discrete_action(1, now_us=1) == pytest.approx(0.4)  # left slow
    assert mcu.on_discrete_action(2, now_us=2) == pytest.approx(0.4)  # stop
    with pytest.raises(ValueError, match="discrete action"):
        mcu.on_discrete_action(5, now_us=3)


def test_the_discrete_table_is_the_mcus_configuration() -> None:
    mcu = PendulumMcu(
        PendulumMcuConfig(filter_alpha=1.0, command_deltas=(-0.3, -0.02, 0, 0.02, 0.3))
    )
    assert mcu.on_discrete_action(4, now_us=0) == pytest.approx(0.3)
    assert mcu.on_discrete_action(1, now_us=1) == pytest.approx(0.28)


@pytest.mark.parametrize(
    ("steps", "message"),
    [
        ((-0.5, 0.0, 0.5), "5 actions, got 3"),
        ((-1.5, -0.1, 0.0, 0.1, 1.5), "in \\[-1, 1\\], got -1.5"),
        ((-0.5, -0.1, math.nan, 0.1, 0.5), "finite"),
    ],
)
def test_a_bad_discrete_table_is_refused(steps: tuple[float, ...], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PendulumMcuConfig(command_deltas=steps)


def test_non_finite_action_is_refused() -> None:
    mcu = PendulumMcu()
    with pytest.raises(ValueError, match="finite"):
        mcu.on_action(math.nan, now_us=0)


def test_twin_trips_safety_when_driven_into_the_end_stop() -> None:
    twin = PendulumTwin()
    twin.reset(seed=0)
    trips = 0
    for _ in range(30):
        reading = twin.step(np.array([1.0], dtype=np.float32))
        trips += bool(reading.safety & SafetyFlag.ARM_LIMIT)
    assert trips > 0
    assert twin.arm_angle() < math.pi / 2  # the arm never passed the servo's range
    twin.close()
