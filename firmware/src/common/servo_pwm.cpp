#include "common/servo_pwm.h"

#include <Arduino.h>

#include "common/pins.h"

namespace board {

void ServoPwm::begin(uint8_t channel, uint8_t pin, robotkit::ServoPulse range) {
  channel_ = channel;
  range_ = range;
  ledcSetup(channel_, kServoFrequencyHz, kServoResolutionBits);  // Arduino-ESP32 2.0.x API
  ledcAttachPin(pin, channel_);
  write(0.0);
}

void ServoPwm::write(double command) {
  const uint32_t pulse = robotkit::servo_pulse_us(command, range_);
  ledcWrite(channel_, robotkit::pulse_to_duty(pulse, kServoResolutionBits,
                                              1000000 / kServoFrequencyHz));
}

void ServoPwm::release() { ledcWrite(channel_, 0); }

}  // namespace board
