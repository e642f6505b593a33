#include "robotkit/session.h"

#include <cmath>
#include <cstring>

namespace robotkit {

namespace p = protocol;

// --- pendulum ---------------------------------------------------------------------------
PendulumPort::PendulumPort(PendulumHardware& hardware, const PendulumMcuConfig& config)
    : hardware_(hardware),
      mcu_(config),
      calibration_(default_calibration(p::RobotKind::kPendulum), config.encoder_counts,
                   config.arm_counts) {}

bool PendulumPort::apply_action(const float* values, size_t count, int64_t now_us) {
  const uint32_t rejected = mcu_.rejected_actions();
  if (count < 1) return false;
  const double set_point = mcu_.on_action(static_cast<double>(values[0]), now_us);
  if (mcu_.rejected_actions() != rejected) return false;
  hardware_.write_servo(calibration_.servo(set_point));
  return true;
}

bool PendulumPort::apply_discrete(uint8_t index, int64_t now_us) {
  const uint32_t rejected = mcu_.rejected_actions();
  const double set_point = mcu_.on_discrete_action(index, now_us);
  if (mcu_.rejected_actions() != rejected) return false;
  hardware_.write_servo(calibration_.servo(set_point));
  return true;
}

void PendulumPort::stop_servos() {
  const double set_point = mcu_.stop_servo(calibration_.arm(hardware_.read_arm()));
  hardware_.write_servo(calibration_.servo(set_point));
}

void PendulumPort::release_servos(int64_t now_us) { mcu_.release_servo(now_us); }

void PendulumPort::apply_calibration(const CalibrationRecord& record) {
  calibration_ = PendulumCalibration(record, mcu_.config().encoder_counts, mcu_.config().arm_counts);
}

SafetyFlag PendulumPort::tick(int64_t now_us, double* observation) {
  const int32_t encoder = calibration_.encoder(hardware_.read_encoder());
  const int32_t arm = calibration_.arm(hardware_.read_arm());
  const PendulumTick out = mcu_.tick(now_us, encoder, arm);
  hardware_.write_servo(calibration_.servo(out.servo_command));
  for (size_t i = 0; i < kPendulumObsSize; ++i) observation[i] = out.observation[i];
  return out.safety;
}

// --- quadruped --------------------------------------------------------------------------
static_assert(QuadrupedCalibration::kServos == kServoCount, "one calibration per servo");

QuadrupedPort::QuadrupedPort(QuadrupedHardware& hardware, const QuadrupedMcuConfig& config)
    : hardware_(hardware), mcu_(config) {}

void QuadrupedPort::drive(bool limp) {
  double commands[kServoCount];
  for (size_t i = 0; i < kServoCount; ++i) {
    commands[i] = calibration_.servo(i, mcu_.to_normalised(i, mcu_.set_points()[i]));
  }
  hardware_.write_servos(commands, limp);
}

bool QuadrupedPort::apply_action(const float* values, size_t count, int64_t now_us) {
  if (count != kServoCount) return false;
  double action[kServoCount];
  for (size_t i = 0; i < kServoCount; ++i) action[i] = static_cast<double>(values[i]);
  const uint32_t rejected = mcu_.rejected_actions();
  mcu_.on_action(action, now_us);
  if (mcu_.rejected_actions() != rejected) return false;
  drive(any(mcu_.active() & SafetyFlag::kLowBattery));
  return true;
}

void QuadrupedPort::stop_servos() {
  mcu_.stop_servos();
  drive(any(mcu_.active() & SafetyFlag::kLowBattery));
}

void QuadrupedPort::apply_calibration(const CalibrationRecord& record) {
  calibration_ = QuadrupedCalibration(record);
}

SafetyFlag QuadrupedPort::tick(int64_t now_us, double* observation) {
  QuadrupedReadings readings{};
  hardware_.read(readings);
  readings.pitch -= calibration_.pitch_offset();
  readings.roll -= calibration_.roll_offset();
  const QuadrupedTick out = mcu_.tick(now_us, readings);
  drive(out.limp);
  for (size_t i = 0; i < kQuadrupedObsSize; ++i) observation[i] = out.observation[i];
  return out.safety;
}

// --- policy store -----------------------------------------------------------------------
bool BufferPolicyStore::write(size_t offset, const uint8_t* data, size_t size) {
  if (offset > capacity_ || size > capacity_ - offset) return false;
  std::memcpy(buffer_ + offset, data, size);
  return true;
}

p::ErrorCode policy_error_code(PolicyError error) {
  switch (error) {
    case PolicyError::kTooShort: return p::ErrorCode::kPolicyTruncated;
    case PolicyError::kBadHeaderCrc:
    case PolicyError::kBadPayloadCrc: return p::ErrorCode::kPolicyBadCrc;
    case PolicyError::kWrongRobot: return p::ErrorCode::kPolicyWrongRobot;
    case PolicyError::kWrongShape: return p::ErrorCode::kPolicyWrongShape;
    case PolicyError::kNone:  // not a refusal; never asked
    case PolicyError::kMisaligned:
    case PolicyError::kBadMagic:
    case PolicyError::kBadVersion:
    case PolicyError::kUnsupported:
    case PolicyError::kPayloadMismatch: break;
  }
  return p::ErrorCode::kPolicyBadFormat;
}

// --- session ----------------------------------------------------------------------------
Session::Session(RobotPort& robot, Outbox& outbox, CalibrationStore* store)
    : robot_(robot),
      outbox_(outbox),
      store_(store),
      codec_(robot.kind()),
      scheduler_(kDefaultStreamPeriodUs),
      calibration_(default_calibration(robot.kind())) {
  robot_.apply_calibration(calibration_);
}

bool Session::load_calibration(const uint8_t* record, size_t size) {
  CalibrationRecord parsed;
  if (decode_calibration(record, size, robot_.kind(), &parsed) != CalibrationStatus::kOk) {
    return false;
  }
  calibration_ = parsed;
  robot_.apply_calibration(calibration_);
  return true;
}

void Session::send_event(p::MessageId id, const uint8_t* payload, size_t size, int64_t now_us,
                         uint8_t safety) {
  event_seq_ = next(event_seq_);
  Header h;
  h.message_id = id;
  h.seq = event_seq_;
  h.ack_seq = ack_seq_;
  h.device_time_us = static_cast<uint64_t>(now_us);
  h.safety = safety;
  uint8_t packet[p::kMaxPacketSize];
  const size_t n = codec_.encode(h, payload, size, packet, sizeof packet);
  if (n > 0) outbox_.send(Channel::kEvent, packet, n);
}

void Session::ack(const Packet& packet, p::AckStatus status, int64_t now_us) {
  uint8_t payload[p::kAckPayload];
  put_ack({static_cast<uint8_t>(packet.header.message_id), status, packet.header.seq,
           next(obs_seq_)},
          payload);
  send_event(p::MessageId::kAck, payload, sizeof payload, now_us);
}

void Session::error(p::ErrorCode code, uint8_t message_id, uint32_t seq, const char* text,
                    int64_t now_us) {
  uint8_t payload[p::kMaxPayload];
  const size_t n = put_error(code, message_id, seq, text, payload);
  send_event(p::MessageId::kError, payload, n, now_us);
}

void Session::on_packet(const uint8_t* data, size_t size, int64_t now_us) {
  Packet packet;
  if (!codec_.decode(data, size, &packet)) {
    // Only what passed the CRC is worth an answer; the header bytes can be trusted then.
    const uint8_t id = data != nullptr && size > p::header::kMessageId ? data[p::header::kMessageId] : 0;
    switch (codec_.last_reject()) {
      case Reject::kWrongRobot:
        error(p::ErrorCode::kWrongRobot, id, 0, "this board is another robot", now_us);
        break;
      case Reject::kUnknownMessage:
        error(p::ErrorCode::kUnknownMessage, id, 0, "unknown message id", now_us);
        break;
      case Reject::kBadPayload:
        error(p::ErrorCode::kBadPacket, id, 0, "payload does not fit the message", now_us);
        break;
      default:
        break;
    }
    return;
  }
  using M = p::MessageId;
  switch (packet.header.message_id) {
    case M::kAction:
    case M::kActionDiscrete: on_action(packet, now_us); return;
    case M::kObservation:
    case M::kAck:
    case M::kSafetyTrip:
    case M::kError:
    case M::kCalibration:
      error(p::ErrorCode::kUnknownMessage, static_cast<uint8_t>(packet.header.message_id),
            packet.header.seq, "devices do not take that message", now_us);
      return;
    default: on_command(packet, now_us); return;
  }
}

void Session::on_action(const Packet& packet, int64_t now_us) {
  const uint8_t id = static_cast<uint8_t>(packet.header.message_id);
  if (!episode_) {
    error(p::ErrorCode::kBadAction, id, packet.header.seq, "no episode: send START_EPISODE first",
          now_us);
    return;
  }
  if (mode_ == p::ControlMode::kOnboard) {  // the policy drives: acknowledged, not applied
    ack_seq_ = packet.header.seq;
    return;
  }
  bool applied;
  if (packet.header.message_id == p::MessageId::kActionDiscrete) {
    applied = robot_.apply_discrete(packet.payload[0], now_us);
  } else {
    float values[kServoCount];
    const size_t n = read_f32_values(packet, values, kServoCount);
    applied = robot_.apply_action(values, n, now_us);
  }
  if (!applied) {
    error(p::ErrorCode::kBadAction, id, packet.header.seq, "non-finite or out-of-range action",
          now_us);
    return;
  }
  ack_seq_ = packet.header.seq;  // acknowledged even while the safety loop holds the servos
}

void Session::attach_policy(PolicyStore& store, PolicyRunner& runner) {
  policy_store_ = &store;
  runner_ = &runner;
}

namespace {
// What a blob must have for this robot: its dims, the action count from the blob's output
// kind (an argmax policy picks one of the discrete actions).
uint16_t expected_actions(const uint8_t* blob, size_t size, p::RobotKind kind) {
  const p::RobotDims dims = p::robot_dims(kind);
  const bool argmax = size > 9 && blob[9] == policy_format::kOutputArgmax;
  return static_cast<uint16_t>(argmax ? dims.discrete_actions : dims.action_dim);
}
}  // namespace

bool Session::load_policy(size_t size) {
  if (policy_store_ == nullptr || size > policy_store_->capacity()) return false;
  const uint8_t* blob = policy_store_->blob();
  const PolicyError error =
      runner_->load(blob, size, static_cast<uint8_t>(robot_.kind()),
                    static_cast<uint16_t>(codec_.observation_dim()),
                    expected_actions(blob, size, robot_.kind()));
  return error == PolicyError::kNone;
}

void Session::refuse_policy(const Packet& packet, p::AckStatus status, p::ErrorCode code,
                            const char* text, int64_t now_us) {
  // the reason first, so a host waiting for the ACK has it when the ACK comes
  error(code, static_cast<uint8_t>(packet.header.message_id), packet.header.seq, text, now_us);
  ack(packet, status, now_us);
}

void Session::on_policy(const Packet& packet, int64_t now_us) {
  using M = p::MessageId;
  const p::AckStatus bad = p::AckStatus::kBadPolicy;
  switch (packet.header.message_id) {
    case M::kMode: {
      if (packet.payload[0] == static_cast<uint8_t>(p::ControlMode::kHost)) {
        mode_ = p::ControlMode::kHost;
        ack(packet, p::AckStatus::kOk, now_us);
        return;
      }
      if (!policy_loaded()) {
        refuse_policy(packet, bad, p::ErrorCode::kNoPolicy, "no policy loaded: upload one first",
                      now_us);
        return;
      }
      if (mode_ != p::ControlMode::kOnboard) runner_->reset();
      mode_ = p::ControlMode::kOnboard;
      ack(packet, p::AckStatus::kOk, now_us);
      return;
    }
    case M::kPolicyBegin: {
      const PolicyBegin begin = read_policy_begin(packet);
      if (mode_ == p::ControlMode::kOnboard) {
        refuse_policy(packet, p::AckStatus::kBusy, p::ErrorCode::kPolicySequence,
                      "the on-board policy runs: send MODE host first", now_us);
        return;
      }
      upload_open_ = false;
      if (runner_ != nullptr) runner_->unload();  // its blob is about to be overwritten
      if (policy_store_ == nullptr) {
        refuse_policy(packet, bad, p::ErrorCode::kPolicyTooLarge, "this board takes no policy",
                      now_us);
        return;
      }
      if (begin.size < policy_format::kHeaderSize) {
        refuse_policy(packet, bad, p::ErrorCode::kPolicyTruncated,
                      "shorter than a policy header", now_us);
        return;
      }
      if (begin.size > policy_store_->capacity() || !policy_store_->begin(begin.size)) {
        refuse_policy(packet, bad, p::ErrorCode::kPolicyTooLarge,
                      "larger than this board's policy store", now_us);
        return;
      }
      upload_open_ = true;
      upload_size_ = begin.size;
      upload_crc_ = begin.crc32;
      upload_received_ = 0;
      ack(packet, p::AckStatus::kOk, now_us);
      return;
    }
    case M::kPolicyChunk: {
      const PolicyChunk chunk = read_policy_chunk(packet);
      if (!upload_open_) {
        refuse_policy(packet, bad, p::ErrorCode::kPolicySequence,
                      "no upload: send POLICY_BEGIN first", now_us);
        return;
      }
      const uint64_t end = static_cast<uint64_t>(chunk.offset) + chunk.size;
      if (end <= upload_received_) {  // a repeat (its ACK was lost): the CRC checks it all
        ack(packet, p::AckStatus::kOk, now_us);
        return;
      }
      if (chunk.offset != upload_received_ || end > upload_size_) {
        refuse_policy(packet, bad, p::ErrorCode::kPolicySequence,
                      end > upload_size_ ? "chunk past the announced size" : "chunk out of order",
                      now_us);
        return;
      }
      if (!policy_store_->write(chunk.offset, chunk.data, chunk.size)) {
        refuse_policy(packet, p::AckStatus::kBusy, p::ErrorCode::kInternal,
                      "could not write the policy store", now_us);
        return;
      }
      upload_received_ = static_cast<uint32_t>(end);
      ack(packet, p::AckStatus::kOk, now_us);
      return;
    }
    default: commit_policy(packet, now_us); return;
  }
}

void Session::commit_policy(const Packet& packet, int64_t now_us) {
  const p::AckStatus bad = p::AckStatus::kBadPolicy;
  if (!upload_open_) {
    refuse_policy(packet, bad, p::ErrorCode::kPolicySequence,
                  "no upload: send POLICY_BEGIN first", now_us);
    return;
  }
  upload_open_ = false;  // one commit per upload, refused or not
  if (upload_received_ != upload_size_) {
    refuse_policy(packet, bad, p::ErrorCode::kPolicyTruncated,
                  "fewer bytes than POLICY_BEGIN announced", now_us);
    return;
  }
  const uint8_t* blob = policy_store_->blob();
  if (crc32(blob, upload_size_) != upload_crc_) {
    refuse_policy(packet, bad, p::ErrorCode::kPolicyBadCrc, "transfer crc-32 does not match",
                  now_us);
    return;
  }
  const PolicyError refused =
      runner_->load(blob, upload_size_, static_cast<uint8_t>(robot_.kind()),
                    static_cast<uint16_t>(codec_.observation_dim()),
                    expected_actions(blob, upload_size_, robot_.kind()));
  if (refused != PolicyError::kNone) {
    refuse_policy(packet, bad, policy_error_code(refused), policy_error_name(refused), now_us);
    return;
  }
  ack(packet, p::AckStatus::kOk, now_us);
}

void Session::step_policy(const double* observation, int64_t now_us) {
  float in[kPolicyMaxObservation];
  const size_t n = codec_.observation_dim();
  for (size_t i = 0; i < n && i < kPolicyMaxObservation; ++i) {
    in[i] = static_cast<float>(observation[i]);
  }
  float action[kPolicyMaxActions] = {};
  const int index = runner_->step(in, action);
  ++policy_steps_;
  // the host's path: the MCU filters the action, and the safety loop may hold the servos
  if (index >= 0) {
    robot_.apply_discrete(static_cast<uint8_t>(index), now_us);
  } else {
    robot_.apply_action(action, runner_->shape().action_dim, now_us);
  }
}

void Session::on_command(const Packet& packet, int64_t now_us) {
  using M = p::MessageId;
  switch (packet.header.message_id) {
    case M::kStartEpisode: {
      const StartEpisode start = read_start_episode(packet);
      robot_.stop_servos();
      episode_ = false;
      pausing_ = true;
      pause_until_us_ = now_us + static_cast<int64_t>(start.servo_stop_ms) * 1000;
      pause_seq_ = packet.header.seq;
      ack_seq_ = p::kNoAck;
      return;  // ACK when the pause is over (poll)
    }
    case M::kStream:
      streaming_ = packet.payload[0] == 1;
      ack(packet, p::AckStatus::kOk, now_us);
      return;
    case M::kConfigure: {
      const Configure c = read_configure(packet);
      const double alpha = static_cast<double>(c.filter_alpha);
      const bool period_ok = c.stream_period_us == 0 || (c.stream_period_us >= kMinStreamPeriodUs &&
                                                         c.stream_period_us <= kMaxStreamPeriodUs);
      if (!period_ok || !(alpha >= 0.0 && alpha <= 1.0)) {
        ack(packet, p::AckStatus::kBadValue, now_us);
        return;
      }
      if (alpha > 0.0) robot_.set_filter_alpha(alpha);
      if (c.stream_period_us != 0) scheduler_ = StreamScheduler(c.stream_period_us);
      ack(packet, p::AckStatus::kOk, now_us);
      return;
    }
    case M::kActionTable: {
      // the codec checked the size (one f32 per discrete action) and that each is finite
      float steps[p::kMaxPayload / 4];
      const size_t count = read_f32_values(packet, steps, p::kMaxPayload / 4);
      double deltas[p::kMaxPayload / 4];
      for (size_t k = 0; k < count; ++k) deltas[k] = static_cast<double>(steps[k]);
      const bool taken = count > 0 && robot_.set_discrete_actions(deltas, count);
      ack(packet, taken ? p::AckStatus::kOk : p::AckStatus::kBadValue, now_us);
      return;
    }
    case M::kReadCalibration: {
      uint8_t record[p::calibration::kMaxRecordSize];
      const size_t n = encode_calibration(calibration_, record, sizeof record);
      send_event(M::kCalibration, record, n, now_us);
      ack(packet, p::AckStatus::kOk, now_us);
      return;
    }
    case M::kWriteCalibration: {
      CalibrationRecord parsed;
      const CalibrationStatus status =
          decode_calibration(packet.payload, packet.payload_size, robot_.kind(), &parsed);
      if (status != CalibrationStatus::kOk) {
        ack(packet, p::AckStatus::kBadCalibration, now_us);
        error(p::ErrorCode::kBadPacket, static_cast<uint8_t>(M::kWriteCalibration),
              packet.header.seq, calibration_status_name(status), now_us);
        return;
      }
      if (store_ != nullptr && !store_->save(packet.payload, packet.payload_size)) {
        ack(packet, p::AckStatus::kBusy, now_us);
        error(p::ErrorCode::kInternal, static_cast<uint8_t>(M::kWriteCalibration),
              packet.header.seq, "could not write the record to flash", now_us);
        return;
      }
      calibration_ = parsed;
      robot_.apply_calibration(calibration_);
      ack(packet, p::AckStatus::kOk, now_us);
      return;
    }
    case M::kSafeStop:
      safe_stop();
      ack(packet, p::AckStatus::kOk, now_us);
      return;
    case M::kPolicyBegin:
    case M::kPolicyChunk:
    case M::kPolicyCommit:
    case M::kMode: on_policy(packet, now_us); return;
    default:  // PING
      ack(packet, p::AckStatus::kOk, now_us);
      return;
  }
}

void Session::safe_stop() {
  robot_.stop_servos();
  streaming_ = false;
  episode_ = false;
  pausing_ = false;
  mode_ = p::ControlMode::kHost;
}

void Session::tick_and_publish(int64_t now_us, bool publish) {
  double observation[kMaxObservation];
  const uint8_t safety = bits(robot_.tick(now_us, observation));
  if (mode_ == p::ControlMode::kOnboard && episode_ && policy_loaded()) {
    step_policy(observation, now_us);
  }
  if (!publish) return;
  obs_seq_ = next(obs_seq_);
  Header h;
  h.message_id = p::MessageId::kObservation;
  h.seq = obs_seq_;
  h.ack_seq = ack_seq_;
  h.device_time_us = static_cast<uint64_t>(now_us);
  h.safety = safety;
  uint8_t payload[p::kMaxPayload];
  const size_t n = put_f32_values(observation, codec_.observation_dim(), payload);
  uint8_t packet[p::kMaxPacketSize];
  const size_t size = codec_.encode(h, payload, n, packet, sizeof packet);
  if (size > 0) outbox_.send(Channel::kStream, packet, size);
  ++observations_;
  const uint8_t trip_bits = static_cast<uint8_t>(0x7F & ~bits(SafetyFlag::kServoStop));
  const uint8_t raised = static_cast<uint8_t>(safety & trip_bits & ~last_safety_);
  last_safety_ = safety;
  if (raised != 0) {
    uint8_t trip[p::kSafetyTripPayload];
    put_safety_trip(raised, trip);
    send_event(p::MessageId::kSafetyTrip, trip, sizeof trip, now_us, safety);
  }
}

void Session::poll(int64_t now_us) {
  if (pausing_ && now_us >= pause_until_us_) {
    pausing_ = false;
    episode_ = true;
    robot_.release_servos(now_us);
    last_safety_ = 0;
    if (policy_loaded()) runner_->reset();  // a fresh recurrent state for each episode
    Packet start{};
    start.header.message_id = p::MessageId::kStartEpisode;
    start.header.seq = pause_seq_;
    ack(start, p::AckStatus::kOk, now_us);
    tick_and_publish(now_us, true);  // the episode's first observation, at once
    scheduler_.reset();
    scheduler_.due(now_us);  // the next one a period from now
    return;
  }
  if (scheduler_.due(now_us)) tick_and_publish(now_us, streaming_);
}

}  // namespace robotkit
