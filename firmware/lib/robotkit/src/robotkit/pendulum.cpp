#include "robotkit/pendulum.h"

#include <cmath>

namespace robotkit {

bool PendulumMcuConfig::valid() const {
  return ExponentialFilter::valid_alpha(filter_alpha) && encoder_counts > 1 && arm_counts > 1 &&
         arm_soft_limit > 0.0 && arm_soft_limit <= 1.0 && spin_limit_rev_s > 0.0 &&
         watchdog_timeout_us > 0;
}

PendulumMcu::PendulumMcu(const PendulumMcuConfig& config)
    : config_(config), filter_(config.filter_alpha), watchdog_(config.watchdog_timeout_us) {}

double PendulumMcu::on_action(double value, int64_t now_us) {
  if (!is_finite(value)) {
    ++rejected_;
    return filter_.value();
  }
  watchdog_.feed(now_us);
  active_ &= ~SafetyFlag::kWatchdog;
  if (any(active_ & kPendulumHalting)) return filter_.value();
  raw_command_ = clamp(value, -1.0, 1.0);
  return filtered_set_point();
}

double PendulumMcu::on_discrete_action(int32_t index, int64_t now_us) {
  if (index < 0 || static_cast<size_t>(index) >= discrete_actions_.size()) {
    ++rejected_;
    return filter_.value();
  }
  return on_action(apply_discrete_action(raw_command_, discrete_actions_[index]), now_us);
}

bool PendulumMcu::set_discrete_actions(const double* deltas, size_t count) {
  if (deltas == nullptr || count != discrete_actions_.size()) return false;
  for (size_t k = 0; k < count; ++k) {
    if (!is_finite(deltas[k]) || deltas[k] < -1.0 || deltas[k] > 1.0) return false;
  }
  for (size_t k = 0; k < count; ++k) discrete_actions_[k] = deltas[k];
  return true;
}

double PendulumMcu::filtered_set_point() {
  const double value = filter_.update(raw_command_);
  const double limit = config_.arm_soft_limit;
  if (std::fabs(value) > limit) {
    pending_ |= SafetyFlag::kArmLimit;
    filter_.set_value(std::copysign(limit, value));
    raw_command_ = filter_.value();
  }
  return filter_.value();
}

double PendulumMcu::stop_servo(int32_t arm) {
  active_ |= SafetyFlag::kServoStop;
  return hold_at(arm);
}

void PendulumMcu::release_servo(int64_t now_us) {
  active_ &= ~SafetyFlag::kServoStop;
  raw_command_ = filter_.value();
  watchdog_.feed(now_us);
}

double PendulumMcu::hold_at(int32_t arm) {
  double value = arm_counts_to_angle(arm) / kArmRangeRad;
  const double limit = config_.arm_soft_limit;
  if (std::fabs(value) > limit) {
    pending_ |= SafetyFlag::kArmLimit;
    value = std::copysign(limit, value);
  }
  filter_.set_value(value);
  raw_command_ = value;
  return value;
}

int32_t PendulumMcu::clamp_arm(int32_t arm) const {
  const int32_t full = config_.arm_counts - 1;
  return arm < 0 ? 0 : (arm > full ? full : arm);
}

double PendulumMcu::arm_counts_to_angle(int32_t counts) const {
  const double full = config_.arm_counts - 1;
  return (clamp_arm(counts) / full * 2.0 - 1.0) * kArmRangeRad;
}

PendulumTick PendulumMcu::tick(int64_t now_us, int32_t encoder, int32_t arm) {
  arm = clamp_arm(arm);
  double pendulum_rev_s = 0.0;
  double arm_rad_s = 0.0;
  if (have_previous_ && now_us > previous_us_) {
    const int64_t dt_us = now_us - previous_us_;
    const int64_t counts = config_.encoder_counts;
    const int64_t full = config_.arm_counts - 1;
    const int32_t delta = wrapped_count_delta(previous_encoder_, encoder, config_.encoder_counts);
    // Integers first, then one division: the same correctly rounded bits as the Python side.
    pendulum_rev_s = static_cast<double>(static_cast<int64_t>(delta) * 1000000) /
                     static_cast<double>(counts * dt_us);
    arm_rad_s = static_cast<double>(arm - previous_arm_) * (2.0 * kArmRangeRad) * 1000000.0 /
                static_cast<double>(full * dt_us);
  }
  have_previous_ = true;
  previous_us_ = now_us;
  previous_encoder_ = encoder;
  previous_arm_ = arm;

  SafetyFlag newly_halted = SafetyFlag::kNone;
  if (std::fabs(pendulum_rev_s) >= config_.spin_limit_rev_s) newly_halted |= SafetyFlag::kSpin;
  if (watchdog_.expired(now_us) && !any(active_ & SafetyFlag::kServoStop)) {
    newly_halted |= SafetyFlag::kWatchdog;
  }
  const bool was_halted = any(active_ & kPendulumHalting);
  active_ = (active_ & SafetyFlag::kServoStop) | newly_halted;
  if (any(newly_halted) && !was_halted) hold_at(arm);
  const SafetyFlag reported = pending_ | active_;
  pending_ = SafetyFlag::kNone;

  const double theta = counts_to_angle(encoder, config_.encoder_counts);
  PendulumTick out{};
  out.observation = {std::cos(theta), std::sin(theta), pendulum_rev_s, arm_counts_to_angle(arm),
                     arm_rad_s, filter_.value()};
  out.servo_command = filter_.value();
  out.safety = reported;
  return out;
}

}  // namespace robotkit
