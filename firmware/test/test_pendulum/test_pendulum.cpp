// The pendulum MCU against the shared vectors, plus the properties the issue asks for:
// the watchdog stops the servo when actions stop; the safety loop wins over any action.
#define RK_SUITE "pendulum"
#include <random>

#include "../support/check.h"
#include "../support/json.h"
#include "robotkit/pendulum.h"

using robotkit::PendulumMcu;
using robotkit::PendulumMcuConfig;
using robotkit::SafetyFlag;

namespace {

PendulumMcuConfig config_from(const rk_json::Value& c) {
  PendulumMcuConfig config;
  config.filter_alpha = c["filter_alpha"].num();
  config.encoder_counts = static_cast<int32_t>(c["encoder_counts"].integer());
  config.arm_counts = static_cast<int32_t>(c["arm_counts"].integer());
  config.arm_soft_limit = c["arm_soft_limit"].num();
  config.spin_limit_rev_s = c["spin_limit_rev_s"].num();
  config.watchdog_timeout_us = c["watchdog_timeout_us"].integer();
  return config;
}

}  // namespace

RK_TEST(safety_bits_and_discrete_table_match_the_vectors) {
  const rk_json::Value data = rk_json::load_vectors("pendulum.json");
  const rk_json::Value& bits = data["safety_bits"];
  RK_CHECK_EQ(bits["ARM_LIMIT"].integer(), robotkit::bits(SafetyFlag::kArmLimit));
  RK_CHECK_EQ(bits["SPIN"].integer(), robotkit::bits(SafetyFlag::kSpin));
  RK_CHECK_EQ(bits["WATCHDOG"].integer(), robotkit::bits(SafetyFlag::kWatchdog));
  RK_CHECK_EQ(bits["JOINT_LIMIT"].integer(), robotkit::bits(SafetyFlag::kJointLimit));
  RK_CHECK_EQ(bits["TILT"].integer(), robotkit::bits(SafetyFlag::kTilt));
  RK_CHECK_EQ(bits["LOW_BATTERY"].integer(), robotkit::bits(SafetyFlag::kLowBattery));
  RK_CHECK_EQ(bits["SERVO_STOP"].integer(), robotkit::bits(SafetyFlag::kServoStop));
  RK_CHECK_EQ(bits.size(), 7);
  const rk_json::Value& table = data["discrete_actions"];
  RK_REQUIRE(table.size() == robotkit::kPendulumDiscreteActions.size());
  for (size_t k = 0; k < table.size(); ++k) {
    RK_CHECK(table[k].num() == robotkit::kPendulumDiscreteActions[k]);
  }
  RK_CHECK(PendulumMcuConfig().valid());
}

RK_TEST(vectors) {
  const rk_json::Value data = rk_json::load_vectors("pendulum.json");
  const double tol = data["tolerance"].num();
  int steps = 0;
  for (const rk_json::Value& c : data["cases"].items) {
    PendulumMcu mcu(config_from(c["config"]));
    const std::string name = c["name"].str();
    for (const rk_json::Value& s : c["steps"].items) {
      const std::string op = s["op"].str();
      const std::string where = name + " step " + std::to_string(steps++) + " " + op;
      if (op == "action" || op == "discrete") {
        const uint32_t rejected = mcu.rejected_actions();
        const double set_point =
            op == "action"
                ? mcu.on_action(s["value"].num(), s["t"].integer())
                : mcu.on_discrete_action(static_cast<int32_t>(s["index"].integer()),
                                         s["t"].integer());
        RK_CHECK_MSG(rk_test::near(set_point, s["set_point"].num(), tol), where);
        RK_CHECK_MSG((mcu.rejected_actions() != rejected) == s["rejected"].truth(), where);
      } else if (op == "tick") {
        const robotkit::PendulumTick out =
            mcu.tick(s["t"].integer(), static_cast<int32_t>(s["encoder"].integer()),
                     static_cast<int32_t>(s["arm"].integer()));
        for (size_t k = 0; k < robotkit::kPendulumObsSize; ++k) {
          RK_CHECK_MSG(rk_test::near(out.observation[k], s["observation"][k].num(), tol),
                       where + " observation " + std::to_string(k) + ": " +
                           rk_test::show(out.observation[k]) + " vs " +
                           rk_test::show(s["observation"][k].num()));
        }
        RK_CHECK_MSG(rk_test::near(out.servo_command, s["servo_command"].num(), tol), where);
        RK_CHECK_MSG(robotkit::bits(out.safety) == s["safety"].integer(),
                     where + " safety " + std::to_string(robotkit::bits(out.safety)) + " vs " +
                         s["safety"].text);
      } else if (op == "stop") {
        RK_CHECK_MSG(rk_test::near(mcu.stop_servo(static_cast<int32_t>(s["arm"].integer())),
                                   s["set_point"].num(), tol),
                     where);
      } else if (op == "release") {
        mcu.release_servo(s["t"].integer());
      } else {
        RK_CHECK_MSG(false, "unknown op " + where);
      }
    }
  }
  RK_CHECK(steps > 300);
}

RK_TEST(watchdog_stops_the_servo_when_actions_stop) {
  PendulumMcuConfig config;
  config.filter_alpha = 1.0;
  config.watchdog_timeout_us = 100000;
  PendulumMcu mcu(config);
  const int32_t arm = 3000;
  mcu.tick(0, 0, arm);
  mcu.on_action(0.6, 1000);  // the host commands far from where the arm is, then goes silent
  int64_t t = 1000;
  bool tripped = false;
  for (int k = 0; k < 40; ++k) {
    t += 25000;
    const robotkit::PendulumTick out = mcu.tick(t, 0, arm);
    if (t - 1000 > config.watchdog_timeout_us) {
      RK_CHECK(robotkit::any(out.safety & SafetyFlag::kWatchdog));
      RK_CHECK(out.servo_command == mcu.arm_counts_to_angle(arm) / robotkit::kArmRangeRad);
      tripped = true;
    } else {
      RK_CHECK(!robotkit::any(out.safety & SafetyFlag::kWatchdog));
      RK_CHECK(out.servo_command == 0.6);
    }
  }
  RK_CHECK(tripped);
}

RK_TEST(safety_wins_over_any_action) {
  // While the pendulum spins at >= 2 rev/s, no action of any value moves the servo, and no
  // action ever commands a set point beyond the soft limit.
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> value(-5.0, 5.0);
  PendulumMcuConfig config;
  config.filter_alpha = 1.0;
  PendulumMcu mcu(config);
  int64_t t = 0;
  int32_t encoder = 0;
  mcu.tick(t, encoder, 2048);
  for (int k = 0; k < 2000; ++k) {
    t += 25000;
    encoder = (encoder + 60) % 1024;  // 60 counts / 25 ms = 2.34 rev/s
    const robotkit::PendulumTick out = mcu.tick(t, encoder, 2048 + (k % 7) * 100);
    RK_REQUIRE(robotkit::any(out.safety & SafetyFlag::kSpin));
    const double held = out.servo_command;
    for (int a = 0; a < 3; ++a) {
      RK_CHECK(mcu.on_action(value(rng), t + 1 + a) == held);
      RK_CHECK(mcu.on_discrete_action(a * 2, t + 10 + a) == held);
    }
  }
  for (int k = 0; k < 2000; ++k) {
    const double set_point = mcu.on_action(value(rng), t + k);
    RK_CHECK(set_point <= config.arm_soft_limit && set_point >= -config.arm_soft_limit);
  }
  RK_CHECK(mcu.on_action(std::nan(""), t) == mcu.set_point());
  RK_CHECK(mcu.rejected_actions() == 1);
}

RK_TEST_MAIN()
