// The device side of the protocol, hardware-free: decodes what the host sends, drives one
// robot's MCU, and writes observations and events. It mirrors the served twin
// (robotkit/devices/server.py) so the host cannot tell a board from the twin:
//
// - two sequence counters (stream: observations; events: ACK, SAFETY_TRIP, ERROR,
//   CALIBRATION), each from 1, wrapping past 0;
// - actions before START_EPISODE (or after SAFE_STOP) are answered ERROR bad_action;
// - START_EPISODE stops the servos for servo_stop_ms, then answers ACK (next_obs_seq = the
//   episode's first observation) and publishes that observation at once;
// - the MCU's tick (state derivation and the safety loop) runs every stream period whether
//   or not the host streams: STREAM only decides whether observations go out;
// - a safety bit newly raised (SERVO_STOP aside) goes out as SAFETY_TRIP after its
//   observation;
// - packets that pass the CRC but name another robot, an unknown message or a bad payload
//   are answered ERROR; the rest of the rejects are only counted (they cannot be trusted);
// - with a policy store attached (attach_policy), the host can upload a policy blob
//   (POLICY_BEGIN, POLICY_CHUNK..., POLICY_COMMIT) and switch to it (MODE onboard): each tick
//   then steps the policy on the tick's own observation and applies its action through the
//   robot port, the very path of a host ACTION, so the action filter and the safety loop
//   keep their authority. A refused blob leaves no policy and the board in host mode;
//   SAFE_STOP and a lost link return it to host mode.
#pragma once

#include <cstddef>
#include <cstdint>

#include "robotkit/calibration.h"
#include "robotkit/codec.h"
#include "robotkit/core.h"
#include "robotkit/pendulum.h"
#include "robotkit/policy.h"
#include "robotkit/quadruped.h"

namespace robotkit {

constexpr uint32_t kDefaultStreamPeriodUs = 25000;  // the authors' board
constexpr uint32_t kMinStreamPeriodUs = 2000;
constexpr uint32_t kMaxStreamPeriodUs = 1000000;
constexpr size_t kMaxObservation = 16;

// Where packets go: the glue publishes stream packets on robotkit/<id>/obs and event packets
// on robotkit/<id>/event (MQTT), or writes both as COBS frames (serial).
enum class Channel : uint8_t { kStream, kEvent };
class Outbox {
 public:
  virtual void send(Channel channel, const uint8_t* packet, size_t size) = 0;

 protected:
  ~Outbox() = default;
};

// Keeps the calibration record across resets (NVS on the board).
class CalibrationStore {
 public:
  virtual bool save(const uint8_t* record, size_t size) = 0;

 protected:
  ~CalibrationStore() = default;
};

// Where an uploaded policy blob goes and is run from, in place: a flash partition
// (memory-mapped once written) or a RAM/PSRAM buffer.
class PolicyStore {
 public:
  virtual size_t capacity() const = 0;
  // Make room for a blob of `size` bytes (erase); false: cannot.
  virtual bool begin(size_t size) = 0;
  virtual bool write(size_t offset, const uint8_t* data, size_t size) = 0;
  // The bytes written so far, 4-byte aligned, readable in place.
  virtual const uint8_t* blob() const = 0;

 protected:
  ~PolicyStore() = default;
};

// A PolicyStore over a caller's buffer (4-byte aligned: a static array or heap/PSRAM).
class BufferPolicyStore final : public PolicyStore {
 public:
  BufferPolicyStore(uint8_t* buffer, size_t capacity) : buffer_(buffer), capacity_(capacity) {}
  size_t capacity() const override { return capacity_; }
  bool begin(size_t size) override { return size <= capacity_; }
  bool write(size_t offset, const uint8_t* data, size_t size) override;
  const uint8_t* blob() const override { return buffer_; }

 private:
  uint8_t* buffer_;
  size_t capacity_;
};

// One robot's MCU behind its sensors and actuators.
class RobotPort {
 public:
  virtual protocol::RobotKind kind() const = 0;
  // False: refused (non-finite value, index out of the table); nothing changed.
  virtual bool apply_action(const float* values, size_t count, int64_t now_us) = 0;
  virtual bool apply_discrete(uint8_t index, int64_t now_us) = 0;
  // ACTION_TABLE: the discrete table's command steps; false (nothing changed) for a robot
  // without one or steps it does not take.
  virtual bool set_discrete_actions(const double* deltas, size_t count) = 0;
  virtual void stop_servos() = 0;
  virtual void release_servos(int64_t now_us) = 0;
  virtual void set_filter_alpha(double alpha) = 0;
  virtual void apply_calibration(const CalibrationRecord& record) = 0;
  // Samples the sensors, runs the MCU tick, drives the actuators; writes the observation
  // (observation_dim values) and returns the safety bits to report.
  virtual SafetyFlag tick(int64_t now_us, double* observation) = 0;

 protected:
  ~RobotPort() = default;
};

// --- the two robots' ports, over the few hardware calls the glue implements ------------
class PendulumHardware {
 public:
  virtual int32_t read_encoder() = 0;         // raw absolute encoder count (10 bit)
  virtual int32_t read_arm() = 0;             // raw arm feedback ADC count (12 bit)
  virtual void write_servo(double command) = 0;  // normalised, [-1, 1]

 protected:
  ~PendulumHardware() = default;
};

class PendulumPort final : public RobotPort {
 public:
  PendulumPort(PendulumHardware& hardware, const PendulumMcuConfig& config = PendulumMcuConfig());
  protocol::RobotKind kind() const override { return protocol::RobotKind::kPendulum; }
  bool apply_action(const float* values, size_t count, int64_t now_us) override;
  bool apply_discrete(uint8_t index, int64_t now_us) override;
  bool set_discrete_actions(const double* deltas, size_t count) override {
    return mcu_.set_discrete_actions(deltas, count);
  }
  void stop_servos() override;
  void release_servos(int64_t now_us) override;
  void set_filter_alpha(double alpha) override { mcu_.set_filter_alpha(alpha); }
  void apply_calibration(const CalibrationRecord& record) override;
  SafetyFlag tick(int64_t now_us, double* observation) override;
  const PendulumMcu& mcu() const { return mcu_; }

 private:
  PendulumHardware& hardware_;
  PendulumMcu mcu_;
  PendulumCalibration calibration_;
};

class QuadrupedHardware {
 public:
  // Fills every field of readings (servo feedback, IMU, position source, battery).
  virtual void read(QuadrupedReadings& readings) = 0;
  // Normalised commands in [-1, 1] per servo (direction, gain and trim applied); limp: no
  // PWM at all.
  virtual void write_servos(const double* commands, bool limp) = 0;

 protected:
  ~QuadrupedHardware() = default;
};

class QuadrupedPort final : public RobotPort {
 public:
  QuadrupedPort(QuadrupedHardware& hardware,
                const QuadrupedMcuConfig& config = QuadrupedMcuConfig());
  protocol::RobotKind kind() const override { return protocol::RobotKind::kQuadruped; }
  bool apply_action(const float* values, size_t count, int64_t now_us) override;
  bool apply_discrete(uint8_t, int64_t) override { return false; }  // no discrete table
  bool set_discrete_actions(const double*, size_t) override { return false; }
  void stop_servos() override;
  void release_servos(int64_t now_us) override { mcu_.release_servos(now_us); }
  void set_filter_alpha(double alpha) override { mcu_.set_filter_alpha(alpha); }
  void apply_calibration(const CalibrationRecord& record) override;
  SafetyFlag tick(int64_t now_us, double* observation) override;
  const QuadrupedMcu& mcu() const { return mcu_; }

 private:
  void drive(bool limp);
  QuadrupedHardware& hardware_;
  QuadrupedMcu mcu_;
  QuadrupedCalibration calibration_;  // trims, directions, gains, IMU offsets
};

// --- the session ------------------------------------------------------------------------
class Session {
 public:
  Session(RobotPort& robot, Outbox& outbox, CalibrationStore* store = nullptr);

  // One packet from the host (an MQTT message, or a frame after COBS decoding).
  void on_packet(const uint8_t* data, size_t size, int64_t now_us);
  // Call often (every loop iteration): runs the tick when due, ends the pause.
  void poll(int64_t now_us);
  // At boot: the record from NVS (ignored, defaults kept, if it does not check).
  bool load_calibration(const uint8_t* record, size_t size);
  // The host is gone (MQTT lost): hold the servos and stop streaming, as SAFE_STOP does
  // (and back to host mode).
  void safe_stop();
  // Lets the host upload a policy into `store` and run it with `runner` (both outlive the
  // session). Without it the policy messages are refused (ERROR policy_too_large, no_policy).
  void attach_policy(PolicyStore& store, PolicyRunner& runner);
  // At boot: a blob already in the store (a flash partition); true if it loaded.
  bool load_policy(size_t size);

  const Codec& codec() const { return codec_; }
  bool streaming() const { return streaming_; }
  bool in_episode() const { return episode_; }
  bool pausing() const { return pausing_; }
  uint32_t stream_period_us() const { return static_cast<uint32_t>(scheduler_.period_us()); }
  uint32_t observations_sent() const { return observations_; }
  uint32_t missed_ticks() const { return scheduler_.missed(); }
  protocol::ControlMode mode() const { return mode_; }
  bool policy_loaded() const { return runner_ != nullptr && runner_->loaded(); }
  uint32_t policy_steps() const { return policy_steps_; }

 private:
  void on_action(const Packet& packet, int64_t now_us);
  void on_command(const Packet& packet, int64_t now_us);
  void on_policy(const Packet& packet, int64_t now_us);
  void refuse_policy(const Packet& packet, protocol::AckStatus status, protocol::ErrorCode code,
                     const char* text, int64_t now_us);
  void commit_policy(const Packet& packet, int64_t now_us);
  void step_policy(const double* observation, int64_t now_us);
  void tick_and_publish(int64_t now_us, bool publish);
  void send_event(protocol::MessageId id, const uint8_t* payload, size_t size, int64_t now_us,
                  uint8_t safety = 0);
  void ack(const Packet& packet, protocol::AckStatus status, int64_t now_us);
  void error(protocol::ErrorCode code, uint8_t message_id, uint32_t seq, const char* text,
             int64_t now_us);
  static uint32_t next(uint32_t seq) { return seq + 1 == 0 ? 1 : seq + 1; }

  RobotPort& robot_;
  Outbox& outbox_;
  CalibrationStore* store_;
  Codec codec_;
  StreamScheduler scheduler_;
  CalibrationRecord calibration_;
  uint32_t obs_seq_ = 0;
  uint32_t event_seq_ = 0;
  uint32_t ack_seq_ = protocol::kNoAck;
  uint8_t last_safety_ = 0;
  bool streaming_ = false;
  bool episode_ = false;
  bool pausing_ = false;
  int64_t pause_until_us_ = 0;
  uint32_t pause_seq_ = 0;
  uint32_t observations_ = 0;
  PolicyStore* policy_store_ = nullptr;
  PolicyRunner* runner_ = nullptr;
  protocol::ControlMode mode_ = protocol::ControlMode::kHost;
  bool upload_open_ = false;
  uint32_t upload_size_ = 0;
  uint32_t upload_crc_ = 0;
  uint32_t upload_received_ = 0;
  uint32_t policy_steps_ = 0;
};

// The error code the protocol gives a PolicyRunner refusal (POLICY_COMMIT).
protocol::ErrorCode policy_error_code(PolicyError error);

}  // namespace robotkit
