// Quadruped board: 8 servos on all 8 LEDC channels, their feedback potentiometers on ADC1,
// a BNO055 IMU over I2C (IMUPLUS fusion: relative yaw, no magnetometer near the servos) and
// the battery through a divider. Everything else is in lib/.
#include <Arduino.h>
#include <Wire.h>

#include "common/board.h"
#include "common/pins.h"
#include "common/servo_pwm.h"
#include "robotkit/sensors.h"
#include "robotkit/session.h"

namespace {

// BNO055 registers (datasheet section 4.3)
constexpr uint8_t kChipId = 0x00;
constexpr uint8_t kEulerHeadingLsb = 0x1A;
constexpr uint8_t kOprMode = 0x3D;
constexpr uint8_t kModeConfig = 0x00;
constexpr uint8_t kModeImuPlus = 0x08;

class QuadrupedHardware final : public robotkit::QuadrupedHardware {
 public:
  void begin() {
    analogReadResolution(12);
    for (size_t i = 0; i < robotkit::kServoCount; ++i) {
      analogSetPinAttenuation(pins_.servo_feedback[i], ADC_11db);
      servos_[i].begin(static_cast<uint8_t>(i), pins_.servo_pwm[i]);
    }
    analogSetPinAttenuation(pins_.battery, ADC_11db);
    Wire.begin(pins_.i2c_sda, pins_.i2c_scl, 100000);  // the BNO055 stretches clocks
    imu_ok_ = read_register(kChipId) == 0xA0 && write_register(kOprMode, kModeConfig);
    delay(25);
    imu_ok_ = imu_ok_ && write_register(kOprMode, kModeImuPlus);
    delay(20);
  }

  void read(robotkit::QuadrupedReadings& r) override {
    for (size_t i = 0; i < robotkit::kServoCount; ++i) {
      r.servo_counts[i] = analogRead(pins_.servo_feedback[i]);
    }
    uint8_t raw[6];
    if (imu_ok_ && read_block(kEulerHeadingLsb, raw, sizeof raw)) {
      const robotkit::EulerAngles a = robotkit::parse_bno055_euler(raw);
      r.yaw = a.yaw;
      r.pitch = a.pitch;
      r.roll = a.roll;
    } else {
      // no IMU answer: NaN fails safe (the MCU raises TILT and takes the safe pose)
      r.yaw = r.pitch = r.roll = NAN;
    }
    // No position source is fitted by default: delta-d reads 0 until one is (README).
    r.x = 0.0;
    r.y = 0.0;
    r.battery_v = robotkit::battery_volts(analogReadMilliVolts(pins_.battery),
                                          board::kBatteryDivider);
  }

  void write_servos(const double* commands, bool limp) override {
    for (size_t i = 0; i < robotkit::kServoCount; ++i) {
      if (limp) {
        servos_[i].release();
      } else {
        servos_[i].write(commands[i]);
      }
    }
  }

 private:
  bool write_register(uint8_t reg, uint8_t value) {
    Wire.beginTransmission(board::kBno055Address);
    Wire.write(reg);
    Wire.write(value);
    return Wire.endTransmission() == 0;
  }
  int read_register(uint8_t reg) {
    uint8_t value = 0;
    return read_block(reg, &value, 1) ? value : -1;
  }
  bool read_block(uint8_t reg, uint8_t* out, size_t size) {
    Wire.beginTransmission(board::kBno055Address);
    Wire.write(reg);
    if (Wire.endTransmission(false) != 0) return false;
    if (Wire.requestFrom(board::kBno055Address, static_cast<uint8_t>(size)) != size) return false;
    for (size_t i = 0; i < size; ++i) out[i] = static_cast<uint8_t>(Wire.read());
    return true;
  }

  board::QuadrupedPins pins_;
  board::ServoPwm servos_[robotkit::kServoCount];
  bool imu_ok_ = false;
};

QuadrupedHardware& hardware() {
  static QuadrupedHardware instance;
  return instance;
}

board::Board& quadruped_board() {
  static robotkit::QuadrupedPort port(hardware());
  static board::Board instance(port, "quadruped");
  return instance;
}

}  // namespace

void setup() {
  hardware().begin();
  quadruped_board().setup();
}

void loop() { quadruped_board().loop(); }
