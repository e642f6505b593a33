// The quadruped MCU against tests/vectors/quadruped.json, and the safety loop winning.
#define RK_SUITE "quadruped"
#include <random>

#include "../support/check.h"
#include "../support/json.h"
#include "robotkit/quadruped.h"

using robotkit::QuadrupedMcu;
using robotkit::QuadrupedMcuConfig;
using robotkit::SafetyFlag;
using robotkit::ServoArray;

namespace {

ServoArray servo_array(const rk_json::Value& v) {
  ServoArray out{};
  for (size_t i = 0; i < robotkit::kServoCount; ++i) out[i] = v[i].num();
  return out;
}

QuadrupedMcuConfig config_from(const rk_json::Value& c) {
  QuadrupedMcuConfig config;
  config.filter_alpha = c["filter_alpha"].num();
  config.servo_home_rad = servo_array(c["servo_home_rad"]);
  config.servo_action_range_rad = servo_array(c["servo_action_range_rad"]);
  config.joint_lower_rad = servo_array(c["joint_lower_rad"]);
  config.joint_upper_rad = servo_array(c["joint_upper_rad"]);
  config.safe_pose_rad = servo_array(c["safe_pose_rad"]);
  config.feedback_counts = static_cast<int32_t>(c["feedback_counts"].integer());
  config.feedback_half_rad = c["feedback_half_rad"].num();
  config.imu_pitch_offset_rad = c["imu_pitch_offset_rad"].num();
  config.imu_roll_offset_rad = c["imu_roll_offset_rad"].num();
  config.heading_rad = c["heading_rad"].num();
  config.tilt_limit_rad = c["tilt_limit_rad"].num();
  config.battery_cutoff_v = c["battery_cutoff_v"].num();
  config.battery_hysteresis_v = c["battery_hysteresis_v"].num();
  config.watchdog_timeout_us = c["watchdog_timeout_us"].integer();
  return config;
}

bool same(const ServoArray& a, const rk_json::Value& b, double tol) {
  for (size_t i = 0; i < robotkit::kServoCount; ++i) {
    if (!rk_test::near(a[i], b[i].num(), tol)) return false;
  }
  return true;
}

}  // namespace

RK_TEST(default_config_is_the_pythons) {
  const rk_json::Value data = rk_json::load_vectors("quadruped.json");
  const QuadrupedMcuConfig vectors = config_from(data["default_config"]);
  const QuadrupedMcuConfig board;
  RK_CHECK(vectors.servo_home_rad == board.servo_home_rad);
  RK_CHECK(vectors.servo_action_range_rad == board.servo_action_range_rad);
  RK_CHECK(vectors.joint_lower_rad == board.joint_lower_rad);
  RK_CHECK(vectors.joint_upper_rad == board.joint_upper_rad);
  RK_CHECK(vectors.safe_pose_rad == board.safe_pose_rad);
  RK_CHECK(vectors.filter_alpha == board.filter_alpha);
  RK_CHECK(vectors.feedback_counts == board.feedback_counts);
  RK_CHECK(vectors.feedback_half_rad == board.feedback_half_rad);
  RK_CHECK(vectors.tilt_limit_rad == board.tilt_limit_rad);
  RK_CHECK(vectors.battery_cutoff_v == board.battery_cutoff_v);
  RK_CHECK(vectors.battery_hysteresis_v == board.battery_hysteresis_v);
  RK_CHECK(vectors.watchdog_timeout_us == board.watchdog_timeout_us);
  RK_CHECK(board.valid());
}

RK_TEST(vectors) {
  const rk_json::Value data = rk_json::load_vectors("quadruped.json");
  const double tol = data["tolerance"].num();
  int steps = 0;
  for (const rk_json::Value& c : data["cases"].items) {
    QuadrupedMcu mcu(config_from(c["config"]));
    for (const rk_json::Value& s : c["steps"].items) {
      const std::string op = s["op"].str();
      const std::string where = c["name"].str() + " step " + std::to_string(steps++) + " " + op;
      if (op == "action") {
        double values[robotkit::kServoCount];
        for (size_t i = 0; i < robotkit::kServoCount; ++i) values[i] = s["values"][i].num();
        const uint32_t rejected = mcu.rejected_actions();
        RK_CHECK_MSG(same(mcu.on_action(values, s["t"].integer()), s["set_points"], tol), where);
        RK_CHECK_MSG((mcu.rejected_actions() != rejected) == s["rejected"].truth(), where);
      } else if (op == "tick") {
        robotkit::QuadrupedReadings r{};
        for (size_t i = 0; i < robotkit::kServoCount; ++i) {
          r.servo_counts[i] = static_cast<int32_t>(s["servo_counts"][i].integer());
        }
        r.yaw = s["yaw"].num();
        r.pitch = s["pitch"].num();
        r.roll = s["roll"].num();
        r.x = s["x"].num();
        r.y = s["y"].num();
        r.battery_v = s["battery_v"].num();
        const robotkit::QuadrupedTick out = mcu.tick(s["t"].integer(), r);
        for (size_t k = 0; k < robotkit::kQuadrupedObsSize; ++k) {
          RK_CHECK_MSG(rk_test::near(out.observation[k], s["observation"][k].num(), tol),
                       where + " observation " + std::to_string(k));
        }
        RK_CHECK_MSG(same(out.set_points_rad, s["set_points"], tol), where);
        RK_CHECK_MSG(out.limp == s["limp"].truth(), where);
        RK_CHECK_MSG(robotkit::bits(out.safety) == s["safety"].integer(),
                     where + " safety " + std::to_string(robotkit::bits(out.safety)));
      } else if (op == "stop") {
        RK_CHECK_MSG(same(mcu.stop_servos(), s["set_points"], tol), where);
      } else if (op == "release") {
        mcu.release_servos(s["t"].integer());
      }
    }
  }
  RK_CHECK(steps > 300);
}

RK_TEST(safety_wins_over_any_action) {
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> value(-3.0, 3.0);
  QuadrupedMcu mcu;
  const QuadrupedMcuConfig& cfg = mcu.config();
  robotkit::QuadrupedReadings r{};
  r.servo_counts.fill(2048);
  r.battery_v = 7.4;
  for (int k = 0; k < 3000; ++k) {
    const int64_t t = 20000 * k;
    r.pitch = (k % 3 == 0) ? 1.0 : 0.0;          // fallen every third tick
    r.battery_v = (k % 5 == 0) ? 6.0 : 7.4;      // and a sagging battery
    if (k % 7 == 0) r.roll = std::nan("");       // and a failed IMU read
    else r.roll = 0.0;
    const robotkit::QuadrupedTick out = mcu.tick(t, r);
    double action[robotkit::kServoCount];
    for (double& a : action) a = value(rng);
    const ServoArray before = mcu.set_points();
    const ServoArray after = mcu.on_action(action, t + 1);
    if (robotkit::any(out.safety & robotkit::kQuadrupedHalting & ~SafetyFlag::kWatchdog)) {
      RK_CHECK(after == before);  // no action moves a halted robot
    }
    if (robotkit::any(out.safety & SafetyFlag::kTilt) && !out.limp) {
      RK_CHECK(out.set_points_rad == cfg.safe_pose_rad);
    }
    if (k % 7 == 0) RK_CHECK(robotkit::any(out.safety & SafetyFlag::kTilt));  // NaN fails safe
    for (size_t i = 0; i < robotkit::kServoCount; ++i) {  // never beyond a joint limit
      RK_CHECK(after[i] >= cfg.joint_lower_rad[i] && after[i] <= cfg.joint_upper_rad[i]);
    }
  }
}

RK_TEST(watchdog_holds_when_actions_stop) {
  QuadrupedMcuConfig config;
  config.watchdog_timeout_us = 100000;
  QuadrupedMcu mcu(config);
  robotkit::QuadrupedReadings r{};
  r.servo_counts.fill(1800);
  r.battery_v = 7.4;
  double action[robotkit::kServoCount] = {0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9};
  mcu.on_action(action, 0);
  const ServoArray moving = mcu.set_points();
  for (int k = 1; k <= 10; ++k) {
    const robotkit::QuadrupedTick out = mcu.tick(25000 * k, r);
    const bool overdue = 25000 * k > config.watchdog_timeout_us;
    RK_CHECK(robotkit::any(out.safety & SafetyFlag::kWatchdog) == overdue);
    if (overdue) {
      for (size_t i = 0; i < robotkit::kServoCount; ++i) {
        RK_CHECK(out.set_points_rad[i] == mcu.counts_to_joint(i, 1800));  // held where it is
      }
    } else {
      RK_CHECK(out.set_points_rad == moving);
    }
  }
}

RK_TEST_MAIN()
