#include "robotkit/core.h"

namespace robotkit {

ExponentialFilter::ExponentialFilter(double alpha, double initial)
    : alpha_(valid_alpha(alpha) ? alpha : 1.0), value_(initial) {}

double ExponentialFilter::update(double command) {
  value_ += alpha_ * (command - value_);
  return value_;
}

bool StreamScheduler::due(int64_t now_us) {
  if (!started_) {
    started_ = true;
    next_due_us_ = now_us + period_us_;
    return true;
  }
  if (now_us < next_due_us_) return false;
  next_due_us_ += period_us_;
  if (next_due_us_ <= now_us) {
    missed_ += static_cast<uint32_t>((now_us - next_due_us_) / period_us_ + 1);
    next_due_us_ = now_us + period_us_;
  }
  return true;
}

int32_t wrapped_count_delta(int32_t previous, int32_t current, int32_t counts_per_rev) {
  if (counts_per_rev <= 0) return 0;
  // 64-bit so that no reading can overflow the subtraction; positive modulo as in Python.
  int64_t delta = (static_cast<int64_t>(current) - previous) % counts_per_rev;
  if (delta < 0) delta += counts_per_rev;
  if (delta > counts_per_rev / 2) delta -= counts_per_rev;
  return static_cast<int32_t>(delta);
}

double counts_to_angle(int32_t count, int32_t counts_per_rev) {
  if (counts_per_rev <= 0) return 0.0;
  int32_t wrapped = count % counts_per_rev;
  if (wrapped < 0) wrapped += counts_per_rev;
  const double angle = wrapped * (2.0 * kPi / counts_per_rev);
  return angle > kPi ? angle - 2.0 * kPi : angle;
}

double clamp(double value, double low, double high) {
  if (value < low) return low;
  if (value > high) return high;
  return value;
}

double wrap_to_pi(double angle) {
  if (!is_finite(angle)) return angle;
  while (angle > kPi) angle -= 2.0 * kPi;
  while (angle <= -kPi) angle += 2.0 * kPi;
  return angle;
}

bool is_finite(double value) {
  // No <cmath> dependence on the bare-metal build; NaN fails the comparison.
  return value == value && value <= 1.7976931348623157e308 && value >= -1.7976931348623157e308;
}

double apply_discrete_action(double command, double delta) {
  return clamp(command + delta, -1.0, 1.0);
}

}  // namespace robotkit
