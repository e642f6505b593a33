// Hobby-servo PWM on the LEDC peripheral: 50 Hz, 14-bit duty (the ESP32-S2 has 8 channels).
#pragma once

#include <cstdint>

#include "robotkit/calibration.h"

namespace board {

class ServoPwm {
 public:
  // Attaches pin to LEDC channel and starts it at command 0 (the centre).
  void begin(uint8_t channel, uint8_t pin, robotkit::ServoPulse range = robotkit::ServoPulse());
  // Normalised command in [-1, 1].
  void write(double command);
  // No pulses at all: the servo goes limp (LOW_BATTERY).
  void release();

 private:
  uint8_t channel_ = 0;
  robotkit::ServoPulse range_;
};

}  // namespace board
