"""The quadruped board's logic: mapping, filter, joint limits, derivation, safety loop."""

from __future__ import annotations

import math

import pytest

from robotkit.mcu.core import SafetyFlag
from robotkit.mcu.quadruped import (
    FEEDBACK_ADC_COUNTS,
    QuadrupedMcu,
    QuadrupedMcuConfig,
    wrap_angle,
)
from robotkit.robots.quadruped import (
    BATTERY_CUTOFF_V,
    JOINT_UPPER_RAD,
    SERVO_ACTION_RANGE_RAD,
    SERVO_HOME_RAD,
)

MID = (FEEDBACK_ADC_COUNTS - 1) / 2
LEVEL = {"yaw": 0.0, "pitch": 0.0, "roll": 0.0, "x": 0.0, "y": 0.0, "battery_v": 7.4}


def home_counts() -> list[int]:
    return [round(MID)] * 8


def tick(mcu: QuadrupedMcu, now_us: int, **changes: float):  # type: ignore[no-untyped-def]
    readings = {**LEVEL, **changes}
    return mcu.tick(now_us, home_counts(), **readings)


def test_action_zero_is_the_home_pose_and_one_the_range_end() -> None:
    mcu = QuadrupedMcu(QuadrupedMcuConfig(filter_alpha=1.0))
    assert mcu.on_action([0.0] * 8, 0) == pytest.approx(SERVO_HOME_RAD)
    hips = mcu.on_action([1.0, -1.0] * 4, 1)
    assert hips[0] == pytest.approx(SERVO_HOME_RAD[0] + SERVO_ACTION_RANGE_RAD[0])
    assert hips[1] == pytest.approx(SERVO_HOME_RAD[1] - SERVO_ACTION_RANGE_RAD[1])


def test_filter_moves_each_servo_by_alpha_of_the_error() -> None:
    mcu = QuadrupedMcu(QuadrupedMcuConfig(filter_alpha=0.5))
    first = mcu.on_action([0.5] * 8, 0)
    second = mcu.on_action([0.5] * 8, 1)
    assert first[0] == pytest.approx(SERVO_HOME_RAD[0] + 0.25 * SERVO_ACTION_RANGE_RAD[0])
    assert second[0] == pytest.approx(SERVO_HOME_RAD[0] + 0.375 * SERVO_ACTION_RANGE_RAD[0])


def test_out_of_range_actions_are_clipped_and_nan_rejected() -> None:
    mcu = QuadrupedMcu(QuadrupedMcuConfig(filter_alpha=1.0))
    assert mcu.on_action([5.0] + [0.0] * 7, 0)[0] == pytest.approx(1.3)
    with pytest.raises(ValueError, match="finite"):
        mcu.on_action([math.nan] + [0.0] * 7, 1)
    with pytest.raises(ValueError, match="8 values"):
        mcu.on_action([0.0] * 7, 2)


def test_knee_clamped_at_the_straight_stop_raises_joint_limit_once() -> None:
    mcu = QuadrupedMcu(QuadrupedMcuConfig(filter_alpha=1.0))
    set_points = mcu.on_action([0.0, 1.0] * 4, 0)
    assert set_points[1] == pytest.approx(JOINT_UPPER_RAD[1]) == pytest.approx(-0.3)
    # the filter state sits at the limit, so it never winds up beyond it
    assert mcu.filters[1].value == pytest.approx((-0.3 - SERVO_HOME_RAD[1]) / 0.8)
    assert SafetyFlag.JOINT_LIMIT in tick(mcu, 1000).safety
    assert SafetyFlag.JOINT_LIMIT not in tick(mcu, 2000).safety


def test_feedback_counts_map_to_joint_angles() -> None:
    mcu = QuadrupedMcu()
    assert mcu.counts_to_joint(0, 0) == pytest.approx(SERVO_HOME_RAD[0] - math.pi / 2)
    assert mcu.counts_to_joint(1, FEEDBACK_ADC_COUNTS - 1) == pytest.approx(
        SERVO_HOME_RAD[1] + math.pi / 2
    )


def test_yaw_zeroes_at_release_and_distance_follows_the_heading() -> None:
    mcu = QuadrupedMcu()
    mcu.stop_servos()
    tick(mcu, 0, yaw=1.0, x=5.0, y=5.0)
    mcu.release_servos(1000)
    first = tick(mcu, 2000, yaw=1.0, x=5.0, y=5.0)
    assert first.observation[8:] == (0.0, 0.0, 0.0, 0.0, 0.0)
    # moved 0.1 m along the start heading (yaw 1.0 in the IMU frame) and turned 0.2 left
    dx, dy = 0.1 * math.cos(1.0), 0.1 * math.sin(1.0)
    moved = tick(mcu, 3000, yaw=1.2, x=5.0 + dx, y=5.0 + dy)
    assert moved.observation[8] == pytest.approx(0.2)
    assert moved.observation[11] == pytest.approx(0.2)
    assert moved.observation[12] == pytest.approx(0.1)
    # sideways motion does not count as distance
    sideways = tick(mcu, 4000, yaw=1.2, x=5.0 + dx - dy, y=5.0 + dy + dx)
    assert sideways.observation[12] == pytest.approx(0.0, abs=1e-12)


def test_yaw_wraps_across_pi() -> None:
    assert wrap_angle(math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    mcu = QuadrupedMcu()
    tick(mcu, 0, yaw=3.1)
    crossed = tick(mcu, 1000, yaw=-3.1)
    assert crossed.observation[11] == pytest.approx(2 * math.pi - 6.2)


def test_tilt_sends_servos_to_the_safe_pose_and_ignores_actions() -> None:
    safe = (0.2, -1.5) * 4
    mcu = QuadrupedMcu(QuadrupedMcuConfig(filter_alpha=1.0, safe_pose_rad=safe))
    mcu.on_action([1.0] * 8, 0)
    fallen = tick(mcu, 1000, roll=1.2)
    assert SafetyFlag.TILT in fallen.safety
    assert fallen.set_points_rad == pytest.approx(safe)
    assert not fallen.limp
    assert mcu.on_action([-1.0] * 8, 2000) == pytest.approx(safe)
    assert SafetyFlag.TILT in tick(mcu, 3000, pitch=-0.9).safety
    upright = tick(mcu, 4000)
    assert SafetyFlag.TILT not in upright.safety
    # actions resume from the safe pose, without a jump
    assert mcu.on_action([0.0] * 8, 5000)[1] == pytest.approx(SERVO_HOME_RAD[1])


def test_low_battery_goes_limp_with_hysteresis() -> None:
    mcu = QuadrupedMcu()
    low = tick(mcu, 0, battery_v=BATTERY_CUTOFF_V - 0.05)
    assert low.limp and SafetyFlag.LOW_BATTERY in low.safety
    still = tick(mcu, 1000, battery_v=BATTERY_CUTOFF_V + 0.1)
    assert still.limp
    recovered = tick(mcu, 2000, battery_v=BATTERY_CUTOFF_V + 0.25)
    assert not recovered.limp and SafetyFlag.LOW_BATTERY not in recovered.safety


def test_low_battery_wins_over_tilt() -> None:
    mcu = QuadrupedMcu()
    both = tick(mcu, 0, battery_v=5.0, roll=1.5)
    assert both.limp
    assert SafetyFlag.LOW_BATTERY | SafetyFlag.TILT in both.safety


def test_watchdog_holds_where_the_servos_are() -> None:
    mcu = QuadrupedMcu(QuadrupedMcuConfig(filter_alpha=1.0, watchdog_timeout_us=100_000))
    mcu.on_action([0.5] * 8, 0)
    assert SafetyFlag.WATCHDOG not in tick(mcu, 100_000).safety
    expired = tick(mcu, 100_001)
    assert SafetyFlag.WATCHDOG in expired.safety
    assert expired.set_points_rad == pytest.approx(SERVO_HOME_RAD, abs=1e-3)  # measured
    mcu.on_action([0.0] * 8, 150_000)
    assert SafetyFlag.WATCHDOG not in tick(mcu, 160_000).safety


def test_servo_stop_holds_home_until_release() -> None:
    mcu = QuadrupedMcu(QuadrupedMcuConfig(filter_alpha=1.0, watchdog_timeout_us=1000))
    mcu.on_action([0.5] * 8, 0)
    assert mcu.stop_servos() == pytest.approx(SERVO_HOME_RAD)
    assert mcu.on_action([1.0] * 8, 10) == pytest.approx(SERVO_HOME_RAD)
    paused = tick(mcu, 1_000_000)  # no watchdog trip during the pause
    assert paused.safety == SafetyFlag.SERVO_STOP
    mcu.release_servos(1_000_000)
    assert tick(mcu, 1_000_500).safety == SafetyFlag.NONE
    assert mcu.on_action([0.5] + [0.0] * 7, 1_000_600)[0] == pytest.approx(0.9)


def test_imu_offsets_are_subtracted_before_the_tilt_check() -> None:
    mcu = QuadrupedMcu(QuadrupedMcuConfig(imu_pitch_offset_rad=0.1, imu_roll_offset_rad=-0.2))
    reading = tick(mcu, 0, pitch=0.1, roll=-0.2)
    assert reading.observation[9:11] == pytest.approx((0.0, 0.0))


def test_config_rejects_wrong_lengths_and_inverted_limits() -> None:
    with pytest.raises(ValueError, match="8 values"):
        QuadrupedMcuConfig(servo_home_rad=(0.0,) * 7)
    with pytest.raises(ValueError, match="lower < upper"):
        QuadrupedMcuConfig(joint_lower_rad=(2.0,) * 8)


def test_reference_tick_reports_zero_yaw_delta_with_a_commanded_heading() -> None:
    mcu = QuadrupedMcu(QuadrupedMcuConfig(heading_rad=0.5))
    mcu.stop_servos()
    tick(mcu, 0, yaw=1.0)
    mcu.release_servos(1000)
    first = tick(mcu, 2000, yaw=1.0)
    assert first.observation[8] == pytest.approx(-0.5)  # yaw relative to the heading
    assert first.observation[11] == 0.0  # Δyaw
    turned = tick(mcu, 3000, yaw=1.1)
    assert turned.observation[11] == pytest.approx(0.1)


@pytest.mark.parametrize("reading", ["pitch", "roll"])
def test_a_failed_imu_read_nan_trips_tilt(reading: str) -> None:
    mcu = QuadrupedMcu()
    assert SafetyFlag.TILT in tick(mcu, 0, **{reading: math.nan}).safety


def test_a_nan_battery_reading_goes_limp() -> None:
    mcu = QuadrupedMcu()
    assert tick(mcu, 0, battery_v=math.nan).limp
