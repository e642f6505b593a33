// Filter, encoder wrap-around, watchdog and stream scheduler against the shared vectors.
#define RK_SUITE "core"
#include "../support/check.h"
#include "../support/json.h"
#include "robotkit/core.h"

using robotkit::CommandWatchdog;
using robotkit::ExponentialFilter;
using robotkit::StreamScheduler;

RK_TEST(filter_sequences) {
  const rk_json::Value data = rk_json::load_vectors("filter.json");
  const double tolerance = data["tolerance"].num();
  for (const rk_json::Value& c : data["cases"].items) {
    ExponentialFilter smoothing(c["alpha"].num(), c["initial"].num());
    for (size_t k = 0; k < c["inputs"].size(); ++k) {
      RK_CHECK_NEAR(smoothing.update(c["inputs"][k].num()), c["outputs"][k].num(), tolerance);
    }
  }
}

RK_TEST(filter_bad_alpha_passes_through) {
  for (double alpha : {0.0, -0.1, 1.5, std::nan("")}) {
    ExponentialFilter smoothing(alpha);
    RK_CHECK(smoothing.alpha() == 1.0);
    RK_CHECK(smoothing.update(0.3) == 0.3);
  }
}

RK_TEST(encoder_wrap_around) {
  const rk_json::Value data = rk_json::load_vectors("encoder.json");
  for (const rk_json::Value& c : data["wrapped_count_delta"].items) {
    RK_CHECK_EQ(robotkit::wrapped_count_delta(static_cast<int32_t>(c["previous"].integer()),
                                              static_cast<int32_t>(c["current"].integer()),
                                              static_cast<int32_t>(c["counts"].integer())),
                c["delta"].integer());
  }
  for (const rk_json::Value& c : data["counts_to_angle"].items) {
    RK_CHECK_NEAR(robotkit::counts_to_angle(static_cast<int32_t>(c["count"].integer()),
                                            static_cast<int32_t>(c["counts"].integer())),
                  c["angle"].num(), data["tolerance"].num());
  }
}

RK_TEST(wrap_extremes_do_not_overflow) {
  RK_CHECK_EQ(robotkit::wrapped_count_delta(INT32_MIN, INT32_MAX, 1024), -1);
  RK_CHECK_EQ(robotkit::wrapped_count_delta(0, 5, 0), 0);
  RK_CHECK(robotkit::counts_to_angle(INT32_MIN, 1024) <= robotkit::kPi);
}

RK_TEST(watchdog_timing) {
  const rk_json::Value data = rk_json::load_vectors("watchdog.json");
  for (const rk_json::Value& c : data["cases"].items) {
    CommandWatchdog watchdog(c["timeout_us"].integer());
    for (const rk_json::Value& e : c["events"].items) {
      if (e["op"].str() == "feed") {
        watchdog.feed(e["t"].integer());
      } else {
        RK_CHECK_MSG(watchdog.expired(e["t"].integer()) == e["expired"].truth(), c["name"].str());
      }
    }
  }
}

RK_TEST(stream_scheduler) {
  const rk_json::Value data = rk_json::load_vectors("scheduler.json");
  for (const rk_json::Value& c : data["cases"].items) {
    StreamScheduler scheduler(c["period_us"].integer());
    for (const rk_json::Value& tick : c["ticks"].items) {
      RK_CHECK_MSG(scheduler.due(tick["t"].integer()) == tick["due"].truth(), c["name"].str());
      RK_CHECK_EQ(scheduler.next_due_us(), tick["next_due_us"].integer());
      RK_CHECK_EQ(scheduler.missed(), tick["missed"].integer());
    }
  }
}

RK_TEST_MAIN()
