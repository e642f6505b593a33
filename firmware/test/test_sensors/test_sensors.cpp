// Sensor frames: AS5040 SSI and BNO055 Euler registers.
#define RK_SUITE "sensors"
#include "../support/check.h"
#include "robotkit/core.h"
#include "robotkit/sensors.h"

using robotkit::As5040Status;

namespace {
uint16_t as5040(uint16_t angle, bool ocf, bool cof, bool lin, bool inc, bool dec) {
  uint16_t frame = static_cast<uint16_t>((angle & 0x3FF) << 6 | ocf << 5 | cof << 4 | lin << 3 |
                                         inc << 2 | dec << 1);
  uint16_t ones = 0;
  for (uint16_t v = frame; v; v >>= 1) ones += v & 1;
  return static_cast<uint16_t>(frame | (ones & 1));  // even parity
}
}  // namespace

RK_TEST(as5040_frames) {
  int32_t count = -1;
  RK_CHECK(robotkit::parse_as5040(as5040(777, true, false, false, false, false), &count) ==
           As5040Status::kOk);
  RK_CHECK_EQ(count, 777);
  RK_CHECK(robotkit::parse_as5040(as5040(1023, true, false, false, true, false), &count) ==
           As5040Status::kOk);  // field drifting is a warning only
  RK_CHECK_EQ(count, 1023);
  count = -1;
  RK_CHECK(robotkit::parse_as5040(as5040(5, false, false, false, false, false), &count) ==
           As5040Status::kNotReady);
  RK_CHECK(robotkit::parse_as5040(as5040(5, true, true, false, false, false), &count) ==
           As5040Status::kOverflow);
  RK_CHECK(robotkit::parse_as5040(as5040(5, true, false, false, true, true), &count) ==
           As5040Status::kMagnetRange);
  RK_CHECK(robotkit::parse_as5040(as5040(5, true, false, false, false, false) ^ 0x0400, &count) ==
           As5040Status::kBadParity);
  RK_CHECK_EQ(count, -1);  // untouched unless the frame is usable
}

RK_TEST(bno055_euler) {
  // heading 90 deg (turned right), roll -10 deg, pitch 45 deg; 1/16 degree per LSB
  const int16_t heading = 90 * 16, roll = -10 * 16, pitch = 45 * 16;
  const uint8_t raw[6] = {static_cast<uint8_t>(heading), static_cast<uint8_t>(heading >> 8),
                          static_cast<uint8_t>(roll), static_cast<uint8_t>(roll >> 8),
                          static_cast<uint8_t>(pitch), static_cast<uint8_t>(pitch >> 8)};
  const robotkit::EulerAngles a = robotkit::parse_bno055_euler(raw);
  RK_CHECK_NEAR(a.yaw, -robotkit::kPi / 2, 1e-12);
  RK_CHECK_NEAR(a.roll, -10 * robotkit::kPi / 180, 1e-12);
  RK_CHECK_NEAR(a.pitch, robotkit::kPi / 4, 1e-12);
  const int16_t west = 270 * 16;
  const uint8_t raw2[6] = {static_cast<uint8_t>(west), static_cast<uint8_t>(west >> 8), 0, 0, 0, 0};
  RK_CHECK_NEAR(robotkit::parse_bno055_euler(raw2, -1, -1).yaw, robotkit::kPi / 2, 1e-12);
  RK_CHECK_NEAR(robotkit::battery_volts(2000, 3.2), 6.4, 1e-12);
}

RK_TEST_MAIN()
