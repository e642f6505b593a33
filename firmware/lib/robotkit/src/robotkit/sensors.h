// Sensor frames, parsed without hardware: the pendulum's AS5040 (10-bit SSI) and the
// quadruped's BNO055 Euler registers. The glue only moves the bits.
#pragma once

#include <cstdint>

namespace robotkit {

enum class As5040Status : uint8_t {
  kOk = 0,
  kNotReady,     // OCF low: offset compensation not finished (just powered up)
  kOverflow,     // COF: CORDIC overflow, the angle is invalid
  kBadParity,    // the 16-bit frame does not have even parity
  kMagnetRange,  // MagINC and MagDEC both set: the magnet is too far or too close
};

// Parses one 16-bit SSI frame (D9..D0, OCF, COF, LIN, MagINC, MagDEC, PAR; MSB first).
// Writes the 10-bit angle only when the frame is usable.
As5040Status parse_as5040(uint16_t frame, int32_t* count);

struct EulerAngles {
  double yaw;    // rad, + = turned left (the BNO055 heading runs clockwise)
  double pitch;  // rad, + = nose down
  double roll;   // rad, + = right side down
};

// BNO055 registers 0x1A..0x1F (heading, roll, pitch; int16 LE, 1/16 degree) to the
// quadruped's angles. pitch_sign and roll_sign (+1 or -1) follow how the board is mounted.
EulerAngles parse_bno055_euler(const uint8_t raw[6], int pitch_sign = 1, int roll_sign = 1);

// A battery divider: ADC millivolts at the pin to the battery voltage.
double battery_volts(uint32_t pin_millivolts, double divider_ratio);

}  // namespace robotkit
