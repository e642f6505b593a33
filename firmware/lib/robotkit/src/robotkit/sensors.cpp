#include "robotkit/sensors.h"

#include "robotkit/core.h"

namespace robotkit {

As5040Status parse_as5040(uint16_t frame, int32_t* count) {
  uint16_t ones = 0;
  for (uint16_t v = frame; v != 0; v = static_cast<uint16_t>(v >> 1)) ones += v & 1u;
  if (ones % 2 != 0) return As5040Status::kBadParity;
  const bool ocf = (frame >> 5) & 1u;
  const bool cof = (frame >> 4) & 1u;
  const bool mag_inc = (frame >> 2) & 1u;
  const bool mag_dec = (frame >> 1) & 1u;
  if (!ocf) return As5040Status::kNotReady;
  if (cof) return As5040Status::kOverflow;
  if (mag_inc && mag_dec) return As5040Status::kMagnetRange;
  *count = static_cast<int32_t>(frame >> 6);
  return As5040Status::kOk;
}

EulerAngles parse_bno055_euler(const uint8_t raw[6], int pitch_sign, int roll_sign) {
  const auto value = [raw](int at) {
    return static_cast<int16_t>(static_cast<uint16_t>(raw[at] | (raw[at + 1] << 8)));
  };
  constexpr double kRadPerLsb = kPi / 180.0 / 16.0;
  EulerAngles out{};
  out.yaw = -wrap_to_pi(value(0) * kRadPerLsb);
  out.roll = (roll_sign < 0 ? -1.0 : 1.0) * value(2) * kRadPerLsb;
  out.pitch = (pitch_sign < 0 ? -1.0 : 1.0) * value(4) * kRadPerLsb;
  return out;
}

double battery_volts(uint32_t pin_millivolts, double divider_ratio) {
  return pin_millivolts * 1e-3 * divider_ratio;
}

}  // namespace robotkit
