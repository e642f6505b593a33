// The pendulum board: derive state, run the safety loop, filter the action.
// Mirrors robotkit/mcu/pendulum.py; the shared vectors in tests/vectors/ are the spec.
//
// An action is applied as soon as it arrives (on_action); sensors are sampled, derived and
// published on the stream tick (tick). Safety bits raised in between go out with the next
// observation. The safety loop always wins: while SPIN, WATCHDOG or SERVO_STOP is in force,
// no action moves the servo, and no set point beyond +-arm_soft_limit is ever commanded.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "robotkit/core.h"

namespace robotkit {

constexpr double kArmRangeRad = kPi / 2;  // half the servo's travel (HS-488HB class: +-90 deg)

// The discrete action table the board boots with (left fast, left slow, stop, right slow,
// right fast): the change of the unfiltered servo command per action. The host sends its
// own with ACTION_TABLE (protocol version 3) before it sends discrete actions. Checked
// against robotkit/robots/pendulum.py by the shared vectors.
constexpr size_t kPendulumDiscreteCount = 5;
using PendulumDiscreteTable = std::array<double, kPendulumDiscreteCount>;
constexpr PendulumDiscreteTable kPendulumDiscreteActions = {-0.5, -0.1, 0.0, 0.1, 0.5};

constexpr SafetyFlag kPendulumHalting =
    SafetyFlag::kSpin | SafetyFlag::kWatchdog | SafetyFlag::kServoStop;

struct PendulumMcuConfig {
  double filter_alpha = 0.5;            // exponential filter, once per applied action
  int32_t encoder_counts = 1024;        // 10-bit absolute encoder
  int32_t arm_counts = 4096;            // 12-bit ADC over the servo's full travel
  double arm_soft_limit = 0.9;          // normalised command where the servo halts
  double spin_limit_rev_s = 2.0;        // halt while |omega| >= this
  int64_t watchdog_timeout_us = 500000;  // no action this long: hold and report

  bool valid() const;
};

// Observation layout (robotkit.robots.pendulum.PENDULUM).
enum class PendulumObs : uint8_t {
  kPendulumCos = 0,
  kPendulumSin = 1,
  kPendulumVelocity = 2,  // rev/s
  kArmAngle = 3,          // rad
  kArmVelocity = 4,       // rad/s
  kServoCommand = 5,
};
constexpr size_t kPendulumObsSize = 6;

struct PendulumTick {
  std::array<double, kPendulumObsSize> observation;
  double servo_command;  // normalised set point now applied, in [-1, 1]
  SafetyFlag safety;     // raised since the previous tick (or still in force)
};

class PendulumMcu {
 public:
  explicit PendulumMcu(const PendulumMcuConfig& config = PendulumMcuConfig());

  // Apply a continuous action in [-1, 1]; returns the servo set point. A non-finite action
  // is rejected: nothing changes (not even the watchdog) and rejected_actions() counts it.
  double on_action(double value, int64_t now_us);
  // Apply one of the discrete actions; an index out of the table is rejected likewise.
  double on_discrete_action(int32_t index, int64_t now_us);
  // Replace the discrete table (ACTION_TABLE): kPendulumDiscreteCount steps, each finite and
  // in [-1, 1]; false, and nothing changed, otherwise.
  bool set_discrete_actions(const double* deltas, size_t count);
  const PendulumDiscreteTable& discrete_actions() const { return discrete_actions_; }

  // The pause between episodes: hold where the arm is; release lets actions apply again.
  double stop_servo(int32_t arm);
  void release_servo(int64_t now_us);

  // One stream tick from raw readings (encoder count, arm ADC count).
  PendulumTick tick(int64_t now_us, int32_t encoder, int32_t arm);

  double arm_counts_to_angle(int32_t counts) const;
  void set_filter_alpha(double alpha) {
    filter_.set_alpha(alpha);
    config_.filter_alpha = filter_.alpha();
  }
  double set_point() const { return filter_.value(); }
  SafetyFlag active() const { return active_; }
  uint32_t rejected_actions() const { return rejected_; }
  const PendulumMcuConfig& config() const { return config_; }

 private:
  double filtered_set_point();
  double hold_at(int32_t arm);
  int32_t clamp_arm(int32_t arm) const;

  PendulumMcuConfig config_;
  ExponentialFilter filter_;
  CommandWatchdog watchdog_;
  double raw_command_ = 0.0;
  PendulumDiscreteTable discrete_actions_ = kPendulumDiscreteActions;
  SafetyFlag active_ = SafetyFlag::kNone;   // halting conditions in force
  SafetyFlag pending_ = SafetyFlag::kNone;  // bits to report with the next observation
  bool have_previous_ = false;
  int64_t previous_us_ = 0;
  int32_t previous_encoder_ = 0;
  int32_t previous_arm_ = 0;
  uint32_t rejected_ = 0;
};

}  // namespace robotkit
