#include "robotkit/quadruped.h"

#include <cmath>

namespace robotkit {

double wrap_angle(double angle) {
  double wrapped = std::fmod(angle + kPi, 2.0 * kPi);
  if (wrapped <= 0.0) wrapped += 2.0 * kPi;
  return wrapped - kPi;
}

bool QuadrupedMcuConfig::valid() const {
  for (size_t i = 0; i < kServoCount; ++i) {
    if (!(joint_lower_rad[i] < joint_upper_rad[i]) || !(servo_action_range_rad[i] > 0.0)) {
      return false;
    }
  }
  return ExponentialFilter::valid_alpha(filter_alpha) && feedback_counts >= 16 &&
         watchdog_timeout_us > 0 && tilt_limit_rad > 0.0;
}

namespace {
std::array<ExponentialFilter, kServoCount> make_filters(double alpha) {
  return {ExponentialFilter(alpha), ExponentialFilter(alpha), ExponentialFilter(alpha),
          ExponentialFilter(alpha), ExponentialFilter(alpha), ExponentialFilter(alpha),
          ExponentialFilter(alpha), ExponentialFilter(alpha)};
}
}  // namespace

QuadrupedMcu::QuadrupedMcu(const QuadrupedMcuConfig& config)
    : config_(config),
      filters_(make_filters(config.filter_alpha)),
      watchdog_(config.watchdog_timeout_us),
      set_points_(config.servo_home_rad) {}

double QuadrupedMcu::to_joint(size_t index, double value) const {
  return config_.servo_home_rad[index] + config_.servo_action_range_rad[index] * value;
}

double QuadrupedMcu::to_normalised(size_t index, double angle) const {
  return (angle - config_.servo_home_rad[index]) / config_.servo_action_range_rad[index];
}

double QuadrupedMcu::counts_to_joint(size_t index, int32_t counts) const {
  const double half = config_.feedback_half_rad;
  return config_.servo_home_rad[index] +
         (2.0 * counts / static_cast<double>(config_.feedback_counts - 1) - 1.0) * half;
}

double QuadrupedMcu::clamped(size_t index, double angle) {
  const double lower = config_.joint_lower_rad[index];
  const double upper = config_.joint_upper_rad[index];
  if (angle < lower || angle > upper) {
    pending_ |= SafetyFlag::kJointLimit;
    return angle < lower ? lower : upper;
  }
  if (!is_finite(angle)) {  // never command NaN: hold the home angle instead
    pending_ |= SafetyFlag::kJointLimit;
    return config_.servo_home_rad[index];
  }
  return angle;
}

void QuadrupedMcu::command(size_t index, double angle) {
  const double value = clamped(index, angle);
  set_points_[index] = value;
  filters_[index].set_value(to_normalised(index, value));
}

const ServoArray& QuadrupedMcu::on_action(const double* values, int64_t now_us) {
  for (size_t i = 0; i < kServoCount; ++i) {
    if (!is_finite(values[i])) {
      ++rejected_;
      return set_points_;
    }
  }
  watchdog_.feed(now_us);
  active_ &= ~SafetyFlag::kWatchdog;
  if (any(active_ & kQuadrupedHalting)) return set_points_;
  for (size_t i = 0; i < kServoCount; ++i) {
    const double target = to_joint(i, filters_[i].update(clamp(values[i], -1.0, 1.0)));
    const double value = clamped(i, target);
    set_points_[i] = value;
    if (value != target) filters_[i].set_value(to_normalised(i, value));
  }
  return set_points_;
}

const ServoArray& QuadrupedMcu::stop_servos() {
  active_ |= SafetyFlag::kServoStop;
  for (size_t i = 0; i < kServoCount; ++i) command(i, config_.servo_home_rad[i]);
  rezero_ = true;
  return set_points_;
}

void QuadrupedMcu::release_servos(int64_t now_us) {
  active_ &= ~SafetyFlag::kServoStop;
  watchdog_.feed(now_us);
  rezero_ = true;
}

QuadrupedTick QuadrupedMcu::tick(int64_t now_us, const QuadrupedReadings& r) {
  const QuadrupedMcuConfig& cfg = config_;
  const double pitch = r.pitch - cfg.imu_pitch_offset_rad;
  const double roll = r.roll - cfg.imu_roll_offset_rad;
  ServoArray joints;
  for (size_t i = 0; i < kServoCount; ++i) joints[i] = counts_to_joint(i, r.servo_counts[i]);

  // yaw, delta-yaw and delta-d (the tick that captures the reference reports zeros)
  if (rezero_) {
    yaw_reference_ = r.yaw;
    yaw_ = wrap_angle(-cfg.heading_rad);  // so this tick's delta-yaw is 0
    x_ = r.x;
    y_ = r.y;
    rezero_ = false;
  }
  const double yaw = wrap_angle(r.yaw - yaw_reference_ - cfg.heading_rad);
  const double yaw_delta = wrap_angle(yaw - yaw_);
  const double heading = yaw_reference_ + cfg.heading_rad;
  const double distance_delta = (r.x - x_) * std::cos(heading) + (r.y - y_) * std::sin(heading);
  yaw_ = yaw;
  x_ = r.x;
  y_ = r.y;

  SafetyFlag newly = SafetyFlag::kNone;
  double battery_limit = cfg.battery_cutoff_v;
  if (any(active_ & SafetyFlag::kLowBattery)) battery_limit += cfg.battery_hysteresis_v;
  if (!(r.battery_v >= battery_limit)) newly |= SafetyFlag::kLowBattery;  // NaN trips
  if (!(std::fabs(pitch) <= cfg.tilt_limit_rad) || !(std::fabs(roll) <= cfg.tilt_limit_rad)) {
    newly |= SafetyFlag::kTilt;  // NaN trips
  }
  if (watchdog_.expired(now_us) && !any(active_ & SafetyFlag::kServoStop)) {
    newly |= SafetyFlag::kWatchdog;
  }
  const SafetyFlag previous = active_;
  active_ = (active_ & SafetyFlag::kServoStop) | newly;

  const bool limp = any(active_ & SafetyFlag::kLowBattery);
  if (limp) {
    if (!any(previous & SafetyFlag::kLowBattery)) {
      for (size_t i = 0; i < kServoCount; ++i) command(i, joints[i]);
    }
  } else if (any(active_ & SafetyFlag::kTilt)) {
    for (size_t i = 0; i < kServoCount; ++i) command(i, cfg.safe_pose_rad[i]);
  } else if (any(active_ & SafetyFlag::kServoStop)) {
    // stop_servos() already set the home pose
  } else if (any(active_ & SafetyFlag::kWatchdog) && !any(previous & SafetyFlag::kWatchdog)) {
    for (size_t i = 0; i < kServoCount; ++i) command(i, joints[i]);
  }

  QuadrupedTick out{};
  for (size_t i = 0; i < kServoCount; ++i) out.observation[i] = joints[i];
  out.observation[8] = yaw;
  out.observation[9] = pitch;
  out.observation[10] = roll;
  out.observation[11] = yaw_delta;
  out.observation[12] = distance_delta;
  out.set_points_rad = set_points_;
  out.limp = limp;
  out.safety = pending_ | active_;
  pending_ = SafetyFlag::kNone;
  return out;
}

}  // namespace robotkit
