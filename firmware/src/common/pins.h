// Pin assignments (LOLIN S2 Mini, ESP32-S2FN4R2). One table per robot; README has the
// wiring. Analog inputs are all on ADC1 (GPIO1..10): ADC2 is unusable while WiFi runs.
#pragma once

#include <cstdint>

namespace board {

constexpr uint8_t kStatusLed = 15;  // the S2 Mini's blue LED

struct PendulumPins {
  uint8_t servo_pwm = 11;    // LEDC channel 0, 50 Hz
  uint8_t arm_feedback = 1;  // ADC1_CH0, servo potentiometer wiper through a divider
  uint8_t encoder_cs = 34;   // AS5040 CSn
  uint8_t encoder_clk = 36;  // AS5040 CLK
  uint8_t encoder_do = 37;   // AS5040 DO
};

struct QuadrupedPins {
  // servo order: FL hip, FL knee, FR hip, FR knee, RL hip, RL knee, RR hip, RR knee
  uint8_t servo_pwm[8] = {11, 12, 13, 14, 16, 17, 18, 21};       // LEDC channels 0..7
  uint8_t servo_feedback[8] = {1, 2, 3, 4, 5, 6, 7, 8};          // ADC1_CH0..CH7
  uint8_t battery = 9;                                           // ADC1_CH8, divider
  uint8_t i2c_sda = 33;                                          // BNO055
  uint8_t i2c_scl = 35;
};

constexpr uint8_t kBno055Address = 0x28;  // ADR pin low
constexpr double kBatteryDivider = 4.0;   // 30k over 10k: 8.4 V full charge reads 2.1 V
constexpr uint8_t kServoResolutionBits = 14;
constexpr uint32_t kServoFrequencyHz = 50;

}  // namespace board
