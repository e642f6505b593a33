// The quadruped board: filter and map the 8 servo actions, derive yaw / delta-yaw /
// delta-d, keep the robot safe. Mirrors robotkit/mcu/quadruped.py (its docstring is the
// prose spec; the shared vectors in tests/vectors/quadruped.json are the executable one).
//
// Safety, every tick, in this priority: LOW_BATTERY (limp) > TILT (safe pose) > SERVO_STOP
// (home pose) > WATCHDOG (hold where they are) > JOINT_LIMIT (clamped, reported once).
// One deliberate difference: a non-finite IMU or battery reading trips TILT / LOW_BATTERY
// here (fail safe), where the Python comparisons would let NaN pass.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "robotkit/core.h"

namespace robotkit {

constexpr size_t kServoCount = 8;  // all 8 LEDC channels of the ESP32-S2
constexpr size_t kQuadrupedObsSize = 13;
using ServoArray = std::array<double, kServoCount>;

constexpr double kHipHomeRad = 0.5;
constexpr double kKneeHomeRad = -1.0;
constexpr double kServoActionRangeRad = 0.8;
constexpr double kKneeStraightStopRad = -0.3;

constexpr SafetyFlag kQuadrupedHalting = SafetyFlag::kLowBattery | SafetyFlag::kTilt |
                                         SafetyFlag::kServoStop | SafetyFlag::kWatchdog;

// Wrapped to (-pi, pi].
double wrap_angle(double angle);

struct QuadrupedMcuConfig {
  double filter_alpha = 0.5;
  ServoArray servo_home_rad = {kHipHomeRad, kKneeHomeRad, kHipHomeRad, kKneeHomeRad,
                               kHipHomeRad, kKneeHomeRad, kHipHomeRad, kKneeHomeRad};
  ServoArray servo_action_range_rad = {0.8, 0.8, 0.8, 0.8, 0.8, 0.8, 0.8, 0.8};
  ServoArray joint_lower_rad = {
      kHipHomeRad - kServoActionRangeRad, kKneeHomeRad - kServoActionRangeRad,
      kHipHomeRad - kServoActionRangeRad, kKneeHomeRad - kServoActionRangeRad,
      kHipHomeRad - kServoActionRangeRad, kKneeHomeRad - kServoActionRangeRad,
      kHipHomeRad - kServoActionRangeRad, kKneeHomeRad - kServoActionRangeRad};
  ServoArray joint_upper_rad = {kHipHomeRad + kServoActionRangeRad, kKneeStraightStopRad,
                                kHipHomeRad + kServoActionRangeRad, kKneeStraightStopRad,
                                kHipHomeRad + kServoActionRangeRad, kKneeStraightStopRad,
                                kHipHomeRad + kServoActionRangeRad, kKneeStraightStopRad};
  ServoArray safe_pose_rad = {kHipHomeRad, kKneeHomeRad, kHipHomeRad, kKneeHomeRad,
                              kHipHomeRad, kKneeHomeRad, kHipHomeRad, kKneeHomeRad};
  int32_t feedback_counts = 4096;
  double feedback_half_rad = kPi / 2;
  double imu_pitch_offset_rad = 0.0;
  double imu_roll_offset_rad = 0.0;
  double heading_rad = 0.0;
  double tilt_limit_rad = kPi / 4;
  double battery_cutoff_v = 6.4;
  double battery_hysteresis_v = 0.2;
  int64_t watchdog_timeout_us = 500000;

  bool valid() const;
};

struct QuadrupedReadings {
  std::array<int32_t, kServoCount> servo_counts;  // feedback ADC counts
  double yaw;                                     // IMU fusion, rad
  double pitch;
  double roll;
  double x;  // position source, m
  double y;
  double battery_v;
};

struct QuadrupedTick {
  std::array<double, kQuadrupedObsSize> observation;
  ServoArray set_points_rad;
  bool limp;  // no PWM while LOW_BATTERY
  SafetyFlag safety;
};

class QuadrupedMcu {
 public:
  explicit QuadrupedMcu(const QuadrupedMcuConfig& config = QuadrupedMcuConfig());

  // Applies 8 values in [-1, 1]; returns the set points. A non-finite value rejects the
  // whole action (nothing changes, the watchdog is not fed; rejected_actions() counts).
  const ServoArray& on_action(const double* values, int64_t now_us);
  const ServoArray& stop_servos();
  void release_servos(int64_t now_us);
  QuadrupedTick tick(int64_t now_us, const QuadrupedReadings& readings);

  void set_filter_alpha(double alpha) {
    for (ExponentialFilter& f : filters_) f.set_alpha(alpha);
    config_.filter_alpha = filters_[0].alpha();
  }
  double to_joint(size_t index, double value) const;
  double to_normalised(size_t index, double angle) const;
  double counts_to_joint(size_t index, int32_t counts) const;
  const ServoArray& set_points() const { return set_points_; }
  SafetyFlag active() const { return active_; }
  uint32_t rejected_actions() const { return rejected_; }
  const QuadrupedMcuConfig& config() const { return config_; }

 private:
  double clamped(size_t index, double angle);
  void command(size_t index, double angle);

  QuadrupedMcuConfig config_;
  std::array<ExponentialFilter, kServoCount> filters_;
  CommandWatchdog watchdog_;
  ServoArray set_points_;
  SafetyFlag active_ = SafetyFlag::kNone;
  SafetyFlag pending_ = SafetyFlag::kNone;
  double yaw_reference_ = 0.0;
  double yaw_ = 0.0;
  double x_ = 0.0;
  double y_ = 0.0;
  bool rezero_ = true;
  uint32_t rejected_ = 0;
};

}  // namespace robotkit
