// A tiny self-contained test framework for the native firmware tests (no downloads).
//
//   RK_TEST(name) { RK_CHECK(a == b); RK_CHECK_NEAR(x, y, tol); RK_REQUIRE(ok); }
//
// Each test prints "PASS <suite>/<name>" or "FAIL <suite>/<name>: <file>:<line>: <what>"; the
// process exits non-zero if anything failed (test_custom_runner.py reads these lines under
// `pio test -e native`). A suite's file ends with RK_TEST_MAIN(); the Makefile links all
// suites into one runner instead (RK_TEST_SINGLE_BINARY).
#pragma once

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace rk_test {

struct Case {
  const char* suite;
  const char* name;
  void (*body)();
  Case* next;
};

struct State {
  Case* head = nullptr;
  Case* tail = nullptr;
  int checks = 0;
  int failures_in_case = 0;
  std::string first_failure;
};

inline State& state() {
  static State s;
  return s;
}

struct Register {
  Register(Case* c) {
    State& s = state();
    if (s.tail) {
      s.tail->next = c;
    } else {
      s.head = c;
    }
    s.tail = c;
  }
};

struct Abort {};  // thrown by RK_REQUIRE on the host only: stops the current case

inline void fail(const char* file, int line, const std::string& what) {
  State& s = state();
  if (s.failures_in_case++ == 0) {
    s.first_failure = std::string(file) + ":" + std::to_string(line) + ": " + what;
  }
}

inline bool near(double a, double b, double tolerance) {
  if (std::isnan(a) || std::isnan(b)) return std::isnan(a) && std::isnan(b);
  if (std::isinf(a) || std::isinf(b)) return a == b;
  return std::fabs(a - b) <= tolerance;
}

inline std::string show(double v) {
  char text[40];
  std::snprintf(text, sizeof text, "%.17g", v);
  return text;
}

// Runs every registered case whose "suite/name" contains filter (all when filter is empty).
inline int run_all(const char* filter = "") {
  State& s = state();
  int passed = 0;
  int failed = 0;
  for (Case* c = s.head; c != nullptr; c = c->next) {
    const std::string full = std::string(c->suite) + "/" + c->name;
    if (filter && *filter && full.find(filter) == std::string::npos) continue;
    s.failures_in_case = 0;
    try {
      c->body();
    } catch (const Abort&) {
    }
    if (s.failures_in_case == 0) {
      ++passed;
      std::printf("PASS %s\n", full.c_str());
    } else {
      ++failed;
      std::printf("FAIL %s: %s (%d failed checks)\n", full.c_str(), s.first_failure.c_str(),
                  s.failures_in_case);
    }
  }
  std::printf("SUMMARY %d passed, %d failed, %d checks\n", passed, failed, s.checks);
  std::fflush(stdout);
  return failed == 0 && passed > 0 ? 0 : 1;
}

}  // namespace rk_test

#ifndef RK_SUITE
#define RK_SUITE "tests"
#endif

#define RK_CAT2(a, b) a##b
#define RK_CAT(a, b) RK_CAT2(a, b)

#define RK_TEST(name)                                                               \
  static void RK_CAT(rk_test_body_, name)();                                        \
  static rk_test::Case RK_CAT(rk_test_case_, name) = {RK_SUITE, #name,              \
                                                      &RK_CAT(rk_test_body_, name), \
                                                      nullptr};                     \
  static rk_test::Register RK_CAT(rk_test_reg_, name)(&RK_CAT(rk_test_case_, name)); \
  static void RK_CAT(rk_test_body_, name)()

#define RK_CHECK_MSG(cond, msg)                             \
  do {                                                      \
    ++rk_test::state().checks;                              \
    if (!(cond)) rk_test::fail(__FILE__, __LINE__, (msg));  \
  } while (0)

#define RK_CHECK(cond) RK_CHECK_MSG(cond, #cond)

#define RK_REQUIRE(cond)                                  \
  do {                                                    \
    ++rk_test::state().checks;                            \
    if (!(cond)) {                                        \
      rk_test::fail(__FILE__, __LINE__, #cond);           \
      throw rk_test::Abort();                             \
    }                                                     \
  } while (0)

#define RK_CHECK_NEAR(a, b, tol)                                                           \
  do {                                                                                     \
    const double rk_a = (a), rk_b = (b);                                                   \
    RK_CHECK_MSG(rk_test::near(rk_a, rk_b, (tol)),                                         \
                 std::string(#a " ~ " #b ": ") + rk_test::show(rk_a) + " vs " + rk_test::show(rk_b)); \
  } while (0)

#define RK_CHECK_EQ(a, b)                                                                  \
  do {                                                                                     \
    const long long rk_a = static_cast<long long>(a), rk_b = static_cast<long long>(b);   \
    RK_CHECK_MSG(rk_a == rk_b, std::string(#a " == " #b ": ") + std::to_string(rk_a) +    \
                                   " vs " + std::to_string(rk_b));                         \
  } while (0)

#ifdef RK_TEST_SINGLE_BINARY
#define RK_TEST_MAIN()
#else
#define RK_TEST_MAIN() \
  int main(int argc, char** argv) { return rk_test::run_all(argc > 1 ? argv[1] : ""); }
#endif
