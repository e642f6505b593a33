// The device session end to end over fake hardware: what the host sees of a board.
#define RK_SUITE "session"
#include <cmath>
#include <vector>

#include "../support/check.h"
#include "robotkit/bytes.h"
#include "robotkit/session.h"

namespace p = robotkit::protocol;
using robotkit::Channel;
using robotkit::Codec;
using robotkit::Packet;
using robotkit::SafetyFlag;

namespace {

struct FakePendulum : robotkit::PendulumHardware {
  int32_t encoder = 512;
  int32_t arm = 2048;
  int spin_counts_per_read = 0;
  std::vector<double> servo;
  int reads = 0;
  int32_t read_encoder() override {
    ++reads;
    encoder = (encoder + spin_counts_per_read) % 1024;
    return encoder;
  }
  int32_t read_arm() override { return arm; }
  void write_servo(double command) override { servo.push_back(command); }
};

struct FakeQuadruped : robotkit::QuadrupedHardware {
  robotkit::QuadrupedReadings readings{};
  std::vector<double> last{};
  bool limp = false;
  FakeQuadruped() {
    readings.servo_counts.fill(2048);
    readings.battery_v = 7.4;
  }
  void read(robotkit::QuadrupedReadings& out) override { out = readings; }
  void write_servos(const double* commands, bool is_limp) override {
    last.assign(commands, commands + robotkit::kServoCount);
    limp = is_limp;
  }
};

struct Host : robotkit::Outbox {
  explicit Host(p::RobotKind kind) : codec(kind) {}
  Codec codec;
  std::vector<Packet> stream;
  std::vector<Packet> events;
  uint32_t seq = 0;
  void send(Channel channel, const uint8_t* data, size_t size) override {
    Packet packet{};
    if (!codec.decode(data, size, &packet)) {
      ++undecodable;
      return;
    }
    (channel == Channel::kStream ? stream : events).push_back(packet);
  }
  std::vector<uint8_t> make(p::MessageId id, const std::vector<uint8_t>& payload) {
    robotkit::Header h;
    h.message_id = id;
    h.seq = ++seq;
    uint8_t out[p::kMaxPacketSize];
    const size_t n = codec.encode(h, payload.data(), payload.size(), out, sizeof out);
    return std::vector<uint8_t>(out, out + n);
  }
  std::vector<uint8_t> action(float value) {
    std::vector<uint8_t> payload(4);
    robotkit::put_f32(payload.data(), value);
    return make(p::MessageId::kAction, payload);
  }
  std::vector<uint8_t> start(uint32_t stop_ms) {
    std::vector<uint8_t> payload(9, 0);
    robotkit::put_u32(payload.data(), stop_ms);
    return make(p::MessageId::kStartEpisode, payload);
  }
  const Packet* last_event(p::MessageId id) const {
    for (size_t i = events.size(); i-- > 0;) {
      if (events[i].header.message_id == id) return &events[i];
    }
    return nullptr;
  }
  int undecodable = 0;
};

void deliver(robotkit::Session& session, const std::vector<uint8_t>& packet, int64_t now) {
  session.on_packet(packet.data(), packet.size(), now);
}

// Runs the session's loop every 1 ms from `from` to `to`.
void run(robotkit::Session& session, int64_t from, int64_t to) {
  for (int64_t t = from; t < to; t += 1000) session.poll(t);
}

float obs(const Packet& packet, size_t index) { return robotkit::get_f32(packet.payload + 4 * index); }

}  // namespace

RK_TEST(boots_silent_but_keeps_the_safety_loop_running) {
  FakePendulum hw;
  Host host(p::RobotKind::kPendulum);
  robotkit::PendulumPort port(hw);
  robotkit::Session session(port, host);
  run(session, 0, 1000000);
  RK_CHECK(host.stream.empty() && host.events.empty());
  RK_CHECK(hw.reads >= 39);  // ticks every 25 ms even while silent
  deliver(session, host.action(0.5f), 1000000);
  const Packet* error = host.last_event(p::MessageId::kError);
  RK_REQUIRE(error != nullptr);
  RK_CHECK(error->payload[0] == static_cast<uint8_t>(p::ErrorCode::kBadAction));
}

RK_TEST(episode_start_pause_ack_and_stream) {
  FakePendulum hw;
  Host host(p::RobotKind::kPendulum);
  robotkit::PendulumPort port(hw);
  robotkit::Session session(port, host);
  deliver(session, host.make(p::MessageId::kStream, {1}), 0);
  RK_REQUIRE(host.last_event(p::MessageId::kAck) != nullptr);
  hw.arm = 2500;
  const std::vector<uint8_t> start = host.start(2000);
  deliver(session, start, 10000);
  run(session, 10000, 2009000);
  RK_CHECK(session.pausing());
  RK_CHECK(host.events.size() == 1);  // no ACK during the pause
  RK_CHECK(!host.stream.empty());
  RK_CHECK(host.stream.back().header.safety & p::kSafetyServoStop);
  const double held = (2500.0 / 4095 * 2 - 1);
  RK_CHECK_NEAR(hw.servo.back(), held, 1e-9);  // the servo stopped where the arm was
  run(session, 2009000, 2012000);
  const Packet* ack = host.last_event(p::MessageId::kAck);
  RK_REQUIRE(ack != nullptr && host.events.size() == 2);
  const robotkit::Ack a = robotkit::read_ack(*ack);
  RK_CHECK(a.acked_message_id == static_cast<uint8_t>(p::MessageId::kStartEpisode));
  RK_CHECK(a.acked_seq == 2 && a.status == p::AckStatus::kOk);
  // the first observation of the episode carries next_obs_seq and no applied action yet
  const Packet* first = nullptr;
  for (const Packet& o : host.stream) {
    if (o.header.seq == a.next_obs_seq) first = &o;
  }
  RK_REQUIRE(first != nullptr);
  RK_CHECK(first->header.ack_seq == p::kNoAck);
  RK_CHECK(!(first->header.safety & p::kSafetyServoStop));
  // actions are acknowledged in the next observations
  const std::vector<uint8_t> act = host.action(0.2f);
  deliver(session, act, 2013000);
  run(session, 2013000, 2040000);
  RK_CHECK(host.stream.back().header.ack_seq == host.seq);
  const float command = obs(host.stream.back(), 5);  // filtered from the held point to 0.2
  RK_CHECK(command < static_cast<float>(held) && command > 0.2f);
  // observation numbers have no gaps
  for (size_t i = 1; i < host.stream.size(); ++i) {
    RK_CHECK(host.stream[i].header.seq == host.stream[i - 1].header.seq + 1);
  }
}

RK_TEST(watchdog_stops_the_servo_when_actions_stop) {
  FakePendulum hw;
  Host host(p::RobotKind::kPendulum);
  robotkit::PendulumPort port(hw);
  robotkit::Session session(port, host);
  deliver(session, host.make(p::MessageId::kStream, {1}), 0);
  deliver(session, host.start(0), 0);
  run(session, 0, 5000);
  hw.arm = 3000;  // the arm is moving right when the host falls silent
  deliver(session, host.action(0.8f), 5000);
  run(session, 5000, 1500000);
  const Packet* trip = host.last_event(p::MessageId::kSafetyTrip);
  RK_REQUIRE(trip != nullptr);
  RK_CHECK(trip->payload[0] == p::kSafetyWatchdog);
  RK_CHECK(host.stream.back().header.safety & p::kSafetyWatchdog);
  const double held = 3000.0 / 4095 * 2 - 1;
  for (size_t i = hw.servo.size() - 20; i < hw.servo.size(); ++i) {
    RK_CHECK_NEAR(hw.servo[i], held, 1e-9);
  }
  int trips = 0;
  for (const Packet& e : host.events) trips += e.header.message_id == p::MessageId::kSafetyTrip;
  RK_CHECK(trips == 1);  // reported once, then carried in every observation
}

RK_TEST(safety_loop_wins_over_any_action) {
  FakePendulum hw;
  Host host(p::RobotKind::kPendulum);
  robotkit::PendulumPort port(hw);
  robotkit::Session session(port, host);
  deliver(session, host.make(p::MessageId::kStream, {1}), 0);
  deliver(session, host.start(0), 0);
  hw.spin_counts_per_read = 80;  // 80 counts per 25 ms tick: 3.1 rev/s
  run(session, 0, 100000);
  RK_REQUIRE(host.stream.back().header.safety & p::kSafetySpin);
  const double held = hw.servo.back();
  for (float value : {-1.0f, 1.0f, 0.9f, -0.3f}) {
    deliver(session, host.action(value), 100000);
    run(session, 100000, 101000);
    RK_CHECK(hw.servo.back() == held);
  }
  const Packet* error = host.last_event(p::MessageId::kError);
  RK_CHECK(error == nullptr);  // refused by the safety loop, not an error
  run(session, 101000, 130000);
  RK_CHECK(host.stream.back().header.ack_seq == host.seq);  // but acknowledged
}

RK_TEST(commands) {
  FakePendulum hw;
  Host host(p::RobotKind::kPendulum);
  robotkit::PendulumPort port(hw);
  struct Store : robotkit::CalibrationStore {
    std::vector<uint8_t> saved;
    bool save(const uint8_t* record, size_t size) override {
      saved.assign(record, record + size);
      return true;
    }
  } store;
  robotkit::Session session(port, host, &store);
  std::vector<uint8_t> configure(8, 0);
  robotkit::put_f32(configure.data(), 1.5f);
  deliver(session, host.make(p::MessageId::kConfigure, configure), 0);
  RK_CHECK(robotkit::read_ack(*host.last_event(p::MessageId::kAck)).status == p::AckStatus::kBadValue);
  robotkit::put_f32(configure.data(), 0.25f);
  robotkit::put_u32(configure.data() + 4, 10000);
  deliver(session, host.make(p::MessageId::kConfigure, configure), 0);
  RK_CHECK(robotkit::read_ack(*host.last_event(p::MessageId::kAck)).status == p::AckStatus::kOk);
  RK_CHECK(session.stream_period_us() == 10000 && port.mcu().config().filter_alpha == 0.25);
  robotkit::put_u32(configure.data() + 4, 1000);
  deliver(session, host.make(p::MessageId::kConfigure, configure), 0);
  RK_CHECK(robotkit::read_ack(*host.last_event(p::MessageId::kAck)).status == p::AckStatus::kBadValue);

  deliver(session, host.make(p::MessageId::kReadCalibration, {}), 0);
  const Packet* record = host.last_event(p::MessageId::kCalibration);
  RK_REQUIRE(record != nullptr);
  std::vector<uint8_t> tuned(record->payload, record->payload + record->payload_size);
  robotkit::CalibrationRecord parsed;
  RK_REQUIRE(robotkit::decode_calibration(tuned.data(), tuned.size(), p::RobotKind::kPendulum,
                                          &parsed) == robotkit::CalibrationStatus::kOk);
  parsed.values[0] = 100.0f;
  uint8_t bytes[p::calibration::kMaxRecordSize];
  const size_t n = robotkit::encode_calibration(parsed, bytes, sizeof bytes);
  deliver(session, host.make(p::MessageId::kWriteCalibration, {bytes, bytes + n}), 0);
  RK_CHECK(robotkit::read_ack(*host.last_event(p::MessageId::kAck)).status == p::AckStatus::kOk);
  RK_CHECK(store.saved == std::vector<uint8_t>(bytes, bytes + n));
  bytes[5] ^= 1;  // damaged on the way
  deliver(session, host.make(p::MessageId::kWriteCalibration, {bytes, bytes + n}), 0);
  RK_CHECK(robotkit::read_ack(*host.last_event(p::MessageId::kAck)).status ==
           p::AckStatus::kBadCalibration);

  deliver(session, host.make(p::MessageId::kPing, {}), 0);
  RK_CHECK(robotkit::read_ack(*host.last_event(p::MessageId::kAck)).acked_seq == host.seq);
  deliver(session, host.make(p::MessageId::kObservation, std::vector<uint8_t>(24, 0)), 0);
  RK_CHECK(host.last_event(p::MessageId::kError)->payload[0] ==
           static_cast<uint8_t>(p::ErrorCode::kUnknownMessage));

  Host other(p::RobotKind::kQuadruped);
  deliver(session, other.make(p::MessageId::kPing, {}), 0);
  RK_CHECK(host.last_event(p::MessageId::kError)->payload[0] ==
           static_cast<uint8_t>(p::ErrorCode::kWrongRobot));
  const size_t events = host.events.size();
  const uint8_t garbage[] = {1, 2, 3, 4, 5};
  session.on_packet(garbage, sizeof garbage, 0);
  session.on_packet(nullptr, 0, 0);
  RK_CHECK(host.events.size() == events);  // untrusted bytes are only counted
  RK_CHECK(session.codec().rejected(robotkit::Reject::kTruncated) == 2);

  deliver(session, host.make(p::MessageId::kStream, {1}), 0);
  deliver(session, host.start(0), 0);
  run(session, 0, 30000);
  deliver(session, host.make(p::MessageId::kSafeStop, {}), 30000);
  RK_CHECK(!session.streaming() && !session.in_episode());
  deliver(session, host.action(0.1f), 31000);
  RK_CHECK(host.last_event(p::MessageId::kError)->payload[0] ==
           static_cast<uint8_t>(p::ErrorCode::kBadAction));
  RK_CHECK(host.undecodable == 0);
}

std::vector<uint8_t> table_payload(const std::vector<float>& steps) {
  std::vector<uint8_t> payload(4 * steps.size());
  for (size_t k = 0; k < steps.size(); ++k) robotkit::put_f32(payload.data() + 4 * k, steps[k]);
  return payload;
}

p::AckStatus last_ack_status(const Host& host) {
  return robotkit::read_ack(*host.last_event(p::MessageId::kAck)).status;
}

RK_TEST(the_host_sets_the_discrete_action_table) {
  FakePendulum hw;
  Host host(p::RobotKind::kPendulum);
  robotkit::PendulumPort port(hw);
  robotkit::Session session(port, host);
  RK_CHECK(port.mcu().discrete_actions() == robotkit::kPendulumDiscreteActions);  // at boot
  deliver(session, host.make(p::MessageId::kActionTable, table_payload({-0.3f, -0.02f, 0, 0.02f, 0.3f})), 0);
  RK_CHECK(last_ack_status(host) == p::AckStatus::kOk);
  RK_CHECK_NEAR(port.mcu().discrete_actions()[4], 0.3, 1e-7);
  deliver(session, host.make(p::MessageId::kStream, {1}), 0);
  deliver(session, host.start(0), 0);
  run(session, 0, 30000);
  deliver(session, host.make(p::MessageId::kActionDiscrete, {4}), 30000);
  const double held = 2048.0 / 4095 * 2 - 1;  // where the servo stopped for the episode
  RK_CHECK_NEAR(port.mcu().set_point(), held + 0.15, 1e-7);  // the new step, filtered (0.5)
  // out of [-1, 1]: refused, and the table the host sent before still holds
  deliver(session, host.make(p::MessageId::kActionTable, table_payload({-1.5f, -0.1f, 0, 0.1f, 1.5f})), 30000);
  RK_CHECK(last_ack_status(host) == p::AckStatus::kBadValue);
  RK_CHECK_NEAR(port.mcu().discrete_actions()[0], -0.3, 1e-7);
  // four steps for five actions: the codec refuses the payload and says so
  const size_t acks = host.events.size();
  deliver(session, host.make(p::MessageId::kActionTable, table_payload({-0.5f, -0.1f, 0.1f, 0.5f})), 30000);
  RK_CHECK(host.events.size() == acks + 1);
  RK_CHECK(host.last_event(p::MessageId::kError)->payload[0] ==
           static_cast<uint8_t>(p::ErrorCode::kBadPacket));
  RK_CHECK_NEAR(port.mcu().discrete_actions()[4], 0.3, 1e-7);

  FakeQuadruped legs;
  Host quadruped_host(p::RobotKind::kQuadruped);
  robotkit::QuadrupedPort quadruped(legs);
  robotkit::Session quadruped_session(quadruped, quadruped_host);
  deliver(quadruped_session, quadruped_host.make(p::MessageId::kActionTable, {}), 0);
  RK_CHECK(last_ack_status(quadruped_host) == p::AckStatus::kBadValue);  // it has no table
}

RK_TEST(quadruped_board) {
  FakeQuadruped hw;
  Host host(p::RobotKind::kQuadruped);
  robotkit::QuadrupedPort port(hw);
  robotkit::Session session(port, host);
  deliver(session, host.make(p::MessageId::kStream, {1}), 0);
  deliver(session, host.start(0), 0);
  run(session, 0, 60000);
  std::vector<uint8_t> payload(32);
  for (size_t i = 0; i < 8; ++i) robotkit::put_f32(payload.data() + 4 * i, 0.5f);
  deliver(session, host.make(p::MessageId::kAction, payload), 60000);
  RK_CHECK_NEAR(hw.last[0], 0.25, 1e-6);  // filtered once, alpha 0.5
  hw.readings.pitch = 1.2;  // it fell
  run(session, 60000, 120000);
  RK_CHECK(host.stream.back().header.safety & p::kSafetyTilt);
  RK_CHECK_NEAR(hw.last[0], 0.0, 1e-9);  // safe pose = home = command 0
  deliver(session, host.make(p::MessageId::kAction, payload), 120000);
  RK_CHECK_NEAR(hw.last[0], 0.0, 1e-9);
  hw.readings.pitch = 0.0;
  hw.readings.battery_v = 6.0;
  run(session, 120000, 150000);
  RK_CHECK(hw.limp && (host.stream.back().header.safety & p::kSafetyLowBattery));
  RK_CHECK(host.stream.back().payload_size == 13 * 4);
}

RK_TEST_MAIN()
