// Pendulum board: one servo (LEDC), the arm's feedback potentiometer (ADC) and an AS5040
// 10-bit absolute encoder on the pendulum (SSI, bit-banged). Everything else is in lib/.
#include <Arduino.h>

#include "common/board.h"
#include "common/pins.h"
#include "common/servo_pwm.h"
#include "robotkit/sensors.h"
#include "robotkit/session.h"

namespace {

class PendulumHardware final : public robotkit::PendulumHardware {
 public:
  void begin() {
    pinMode(pins_.encoder_cs, OUTPUT);
    pinMode(pins_.encoder_clk, OUTPUT);
    pinMode(pins_.encoder_do, INPUT);
    digitalWrite(pins_.encoder_cs, HIGH);
    digitalWrite(pins_.encoder_clk, HIGH);
    analogReadResolution(12);  // the MCU's arm counts are 12-bit (the S2 defaults to 13)
    analogSetPinAttenuation(pins_.arm_feedback, ADC_11db);
    servo_.begin(0, pins_.servo_pwm, robotkit::ServoPulse{900, 2100});  // HS-488HB: +-90 deg
  }

  int32_t read_encoder() override {
    // AS5040 SSI: CSn low, then 16 bits MSB first, each valid after a rising clock edge.
    digitalWrite(pins_.encoder_cs, LOW);
    delayMicroseconds(1);
    uint16_t frame = 0;
    for (int bit = 0; bit < 16; ++bit) {
      digitalWrite(pins_.encoder_clk, LOW);
      delayMicroseconds(1);
      digitalWrite(pins_.encoder_clk, HIGH);
      delayMicroseconds(1);
      frame = static_cast<uint16_t>((frame << 1) | (digitalRead(pins_.encoder_do) & 1));
    }
    digitalWrite(pins_.encoder_cs, HIGH);
    int32_t count = last_count_;
    if (robotkit::parse_as5040(frame, &count) == robotkit::As5040Status::kOk) {
      last_count_ = count;
    } else {
      ++encoder_errors_;  // keep the last good angle (the MCU derives zero motion)
    }
    return last_count_;
  }

  int32_t read_arm() override { return analogRead(pins_.arm_feedback); }

  void write_servo(double command) override { servo_.write(command); }

 private:
  board::PendulumPins pins_;
  board::ServoPwm servo_;
  int32_t last_count_ = 0;
  uint32_t encoder_errors_ = 0;
};

PendulumHardware& hardware() {
  static PendulumHardware instance;
  return instance;
}

board::Board& pendulum_board() {
  static robotkit::PendulumPort port(hardware());
  static board::Board instance(port, "pendulum");
  return instance;
}

}  // namespace

void setup() {
  hardware().begin();
  pendulum_board().setup();
}

void loop() { pendulum_board().loop(); }
