// libFuzzer target: arbitrary bytes through everything that reads the wire. Under
// -fsanitize=fuzzer,address,undefined any fault, leak or UB aborts the run; a decoded packet
// that does not re-encode to the same bytes traps too.
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "robotkit/calibration.h"
#include "robotkit/codec.h"
#include "robotkit/framing.h"
#include "robotkit/pendulum.h"
#include "robotkit/session.h"

namespace {

namespace p = robotkit::protocol;

struct NullPendulum : robotkit::PendulumHardware {
  int32_t encoder = 0;
  int32_t read_encoder() override { return encoder = (encoder + 7) % 1024; }
  int32_t read_arm() override { return 2048; }
  void write_servo(double command) override {
    if (!(command >= -1.0 && command <= 1.0)) __builtin_trap();
  }
};

struct CheckingOutbox : robotkit::Outbox {
  robotkit::Codec host{p::RobotKind::kPendulum};
  void send(robotkit::Channel, const uint8_t* data, size_t size) override {
    robotkit::Packet packet;
    if (!host.decode(data, size, &packet)) __builtin_trap();  // the board only sends valid packets
  }
};

void decode_one(robotkit::Codec& codec, robotkit::PendulumMcu& mcu, const uint8_t* data,
                size_t size) {
  robotkit::Packet packet;
  if (!codec.decode(data, size, &packet)) return;
  uint8_t again[p::kMaxPacketSize];
  const size_t n = codec.encode(packet.header, packet.payload, packet.payload_size, again,
                                sizeof again);
  // reserved bytes are ignored on receipt and written as 0: compare everything else
  if (n != size || std::memcmp(again, data, 22) != 0 ||
      std::memcmp(again + 24, data + 24, size - 26) != 0) {
    __builtin_trap();
  }
  if (packet.header.message_id == p::MessageId::kAction && codec.kind() == p::RobotKind::kPendulum) {
    float value = 0.0f;
    robotkit::read_f32_values(packet, &value, 1);
    const double set_point = mcu.on_action(static_cast<double>(value), packet.header.seq);
    if (!(set_point >= -1.0 && set_point <= 1.0)) __builtin_trap();
  }
  if (packet.header.message_id == p::MessageId::kWriteCalibration) {
    robotkit::CalibrationRecord record;
    robotkit::decode_calibration(packet.payload, packet.payload_size, codec.kind(), &record);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  robotkit::Codec pendulum(p::RobotKind::kPendulum);
  robotkit::Codec quadruped(p::RobotKind::kQuadruped);
  robotkit::PendulumMcu mcu;
  // as one MQTT message
  decode_one(pendulum, mcu, data, size);
  decode_one(quadruped, mcu, data, size);
  robotkit::CalibrationRecord record;
  robotkit::decode_calibration(data, size, p::RobotKind::kPendulum, &record);
  // as packets to a whole board session (commands, actions, calibration writes)
  NullPendulum hardware;
  robotkit::PendulumPort port(hardware);
  CheckingOutbox outbox;
  robotkit::Session session(port, outbox);
  session.on_packet(data, size, 0);
  session.poll(3000000);
  // as a serial byte stream: frames, COBS, packets
  robotkit::FrameSplitter splitter;
  uint8_t packet[p::kMaxEncodedFrame];
  for (size_t i = 0; i < size; ++i) {
    if (!splitter.feed(data[i])) continue;
    size_t decoded = 0;
    if (robotkit::cobs_decode(splitter.frame(), splitter.size(), packet, sizeof packet,
                              &decoded)) {
      decode_one(pendulum, mcu, packet, decoded);
      session.on_packet(packet, decoded, static_cast<int64_t>(i) * 1000);
      session.poll(static_cast<int64_t>(i) * 1000 + 500);
    }
  }
  mcu.tick(static_cast<int64_t>(size) * 1000, size > 0 ? data[0] * 4 : 0,
           size > 1 ? data[1] * 16 : 2048);
  return 0;
}
