// Robot-independent MCU building blocks; mirrors robotkit/mcu/core.py.
//
// Hardware-free: no Arduino headers, no heap, no exceptions. Times are device microseconds
// as signed 64-bit integers (esp_timer_get_time()), so nothing wraps in a robot's lifetime.
// Arithmetic is double precision in the same order as the Python side, so both give the same
// bits for the shared vectors (build with -ffp-contract=off).
#pragma once

#include <cstdint>

namespace robotkit {

// Bits of the safety byte every observation carries (same bits as robotkit.mcu.SafetyFlag).
enum class SafetyFlag : uint8_t {
  kNone = 0,
  kArmLimit = 1u << 0,    // pendulum: the arm reached an end position; the servo halts there
  kSpin = 1u << 1,        // pendulum: spinning at 2 rev/s or more; the servo halts
  kWatchdog = 1u << 2,    // no action within the watchdog timeout; the servos hold
  kJointLimit = 1u << 3,  // quadruped: a commanded joint position was clamped to its limit
  kTilt = 1u << 4,        // quadruped: pitch or roll beyond the tilt limit; safe pose
  kLowBattery = 1u << 5,  // quadruped: battery below the cut-off; servos limp
  kServoStop = 1u << 6,   // the servos are stopped between episodes (the 2 s pause)
  // bit 7: unassigned
};
static_assert(sizeof(SafetyFlag) == 1, "the safety byte is one byte on the wire");

constexpr SafetyFlag operator|(SafetyFlag a, SafetyFlag b) {
  return static_cast<SafetyFlag>(static_cast<uint8_t>(a) | static_cast<uint8_t>(b));
}
constexpr SafetyFlag operator&(SafetyFlag a, SafetyFlag b) {
  return static_cast<SafetyFlag>(static_cast<uint8_t>(a) & static_cast<uint8_t>(b));
}
constexpr SafetyFlag operator~(SafetyFlag a) {
  return static_cast<SafetyFlag>(static_cast<uint8_t>(~static_cast<uint8_t>(a)));
}
inline SafetyFlag& operator|=(SafetyFlag& a, SafetyFlag b) { return a = a | b; }
inline SafetyFlag& operator&=(SafetyFlag& a, SafetyFlag b) { return a = a & b; }
constexpr bool any(SafetyFlag a) { return static_cast<uint8_t>(a) != 0; }
constexpr uint8_t bits(SafetyFlag a) { return static_cast<uint8_t>(a); }

// y <- y + alpha * (u - y), once per applied action.
class ExponentialFilter {
 public:
  // alpha outside (0, 1] (or NaN) is replaced by 1: the filter then passes commands through.
  explicit ExponentialFilter(double alpha, double initial = 0.0);
  double update(double command);
  void reset(double value = 0.0) { value_ = value; }
  double value() const { return value_; }
  void set_value(double value) { value_ = value; }
  double alpha() const { return alpha_; }
  // CONFIGURE: a new coefficient from now on (ignored unless in (0, 1]).
  void set_alpha(double alpha) {
    if (valid_alpha(alpha)) alpha_ = alpha;
  }
  static bool valid_alpha(double alpha) { return alpha > 0.0 && alpha <= 1.0; }

 private:
  double alpha_;
  double value_;
};

// Trips when no action arrived for strictly more than timeout_us of device time.
class CommandWatchdog {
 public:
  explicit CommandWatchdog(int64_t timeout_us) : timeout_us_(timeout_us) {}
  void feed(int64_t now_us) {
    last_feed_us_ = now_us;
    fed_ = true;
  }
  // Never before the first feed; never while time runs backwards.
  bool expired(int64_t now_us) const { return fed_ && now_us - last_feed_us_ > timeout_us_; }
  int64_t timeout_us() const { return timeout_us_; }

 private:
  int64_t timeout_us_;
  int64_t last_feed_us_ = 0;
  bool fed_ = false;
};

// When the next observation is due: every period_us, never in bursts (see core.py).
class StreamScheduler {
 public:
  explicit StreamScheduler(int64_t period_us) : period_us_(period_us > 0 ? period_us : 1) {}
  bool due(int64_t now_us);
  void reset() { started_ = false; }
  int64_t next_due_us() const { return next_due_us_; }
  uint32_t missed() const { return missed_; }
  int64_t period_us() const { return period_us_; }

 private:
  int64_t period_us_;
  int64_t next_due_us_ = 0;
  bool started_ = false;
  uint32_t missed_ = 0;
};

// Shortest signed difference between two absolute-encoder readings (wrap-around).
int32_t wrapped_count_delta(int32_t previous, int32_t current, int32_t counts_per_rev);

// Encoder count to an angle in rad, wrapped to (-pi, pi].
double counts_to_angle(int32_t count, int32_t counts_per_rev);

// A discrete action moves the (unfiltered) command by delta, kept within [-1, 1].
double apply_discrete_action(double command, double delta);

double clamp(double value, double low, double high);
// Angle wrapped to (-pi, pi] (for finite input).
double wrap_to_pi(double angle);
bool is_finite(double value);

constexpr double kPi = 3.14159265358979323846;

}  // namespace robotkit
