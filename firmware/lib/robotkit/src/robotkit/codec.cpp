#include "robotkit/codec.h"

#include <cstring>

#include "robotkit/bytes.h"
#include "robotkit/framing.h"

namespace robotkit {

namespace p = protocol;

const char* reject_name(Reject reason) {
  switch (reason) {
    case Reject::kNone: return "none";
    case Reject::kTruncated: return "truncated";
    case Reject::kOversized: return "oversized";
    case Reject::kWrongVersion: return "wrong_version";
    case Reject::kBadCrc: return "bad_crc";
    case Reject::kWrongRobot: return "wrong_robot";
    case Reject::kUnknownMessage: return "unknown_message";
    case Reject::kBadLength: return "bad_length";
    case Reject::kBadPayload: return "bad_payload";
  }
  return "?";
}

Codec::Codec(p::RobotKind kind) : kind_(kind), dims_(p::robot_dims(kind)) {}

uint32_t Codec::rejected_total() const {
  uint32_t total = 0;
  for (uint32_t count : rejected_) total += count;
  return total;
}

Reject Codec::check(const uint8_t* data, size_t size) const {
  if (size < p::kHeaderSize + p::kCrcSize) return Reject::kTruncated;
  if (size > p::kMaxPacketSize) return Reject::kOversized;
  const uint8_t version = data[p::header::kVersion];
  if (version < p::kMinProtocolVersion || version > p::kProtocolVersion) {
    return Reject::kWrongVersion;
  }
  const size_t length = get_u16(data + p::header::kPayloadLength);
  if (length > p::kMaxPayload) return Reject::kOversized;
  if (size < p::kHeaderSize + length + p::kCrcSize) return Reject::kTruncated;
  if (size > p::kHeaderSize + length + p::kCrcSize) return Reject::kBadLength;
  const uint16_t stored = get_u16(data + p::kHeaderSize + length);
  if (crc16(data, p::kHeaderSize + length) != stored) return Reject::kBadCrc;
  if (data[p::header::kRobotKind] != static_cast<uint8_t>(kind_)) return Reject::kWrongRobot;
  const uint8_t id = data[p::header::kMessageId];
  if (!p::is_known_message(id)) return Reject::kUnknownMessage;
  if (version < p::message_version(id)) return Reject::kUnknownMessage;  // not in that version
  return Reject::kNone;
}

bool Codec::payload_fits(p::MessageId id, const uint8_t* payload, size_t size) const {
  using M = p::MessageId;
  switch (id) {
    case M::kObservation: return size == 4 * dims_.observation_dim;
    case M::kAction: return size == 4 * dims_.action_dim;
    case M::kActionDiscrete: return size == p::kActionDiscretePayload;
    case M::kPing:
    case M::kReadCalibration:
    case M::kSafeStop:
    case M::kPolicyCommit: return size == 0;
    case M::kStartEpisode: return size == p::kStartEpisodePayload;
    case M::kStream: return size == p::kStreamPayload && payload[0] <= 1;
    case M::kConfigure:
      return size == p::kConfigurePayload && is_finite(static_cast<double>(get_f32(payload)));
    case M::kWriteCalibration:
    case M::kCalibration: return true;  // the record checks itself (calibration.h)
    case M::kPolicyBegin: return size == p::kPolicyBeginPayload;
    case M::kPolicyChunk:
      return size > p::kPolicyChunkHeadPayload &&
             size <= p::kPolicyChunkHeadPayload + p::kPolicyChunkMaxData;
    case M::kMode:
      return size == p::kModePayload &&
             payload[0] <= static_cast<uint8_t>(p::ControlMode::kOnboard);
    case M::kActionTable: {
      if (size != 4 * dims_.discrete_actions) return false;
      for (size_t k = 0; k < dims_.discrete_actions; ++k) {
        if (!is_finite(static_cast<double>(get_f32(payload + 4 * k)))) return false;
      }
      return true;
    }
    case M::kAck: return size == p::kAckPayload && p::is_ack_status(payload[1]);
    case M::kSafetyTrip: return size == p::kSafetyTripPayload;
    case M::kError:
      return size >= p::kErrorHeadPayload && size <= p::kErrorHeadPayload + p::kErrorMaxText &&
             p::is_error_code(payload[0]) &&
             valid_utf8(payload + p::kErrorHeadPayload, size - p::kErrorHeadPayload);
  }
  return false;
}

bool Codec::decode(const uint8_t* data, size_t size, Packet* out) {
  Reject reason = data == nullptr ? Reject::kTruncated : check(data, size);
  const size_t length = reason == Reject::kNone ? get_u16(data + p::header::kPayloadLength) : 0;
  const p::MessageId id =
      reason == Reject::kNone ? static_cast<p::MessageId>(data[p::header::kMessageId]) : p::MessageId{};
  if (reason == Reject::kNone && !payload_fits(id, data + p::kHeaderSize, length)) {
    reason = Reject::kBadPayload;
  }
  last_reject_ = reason;
  if (reason != Reject::kNone) {
    ++rejected_[static_cast<size_t>(reason)];
    return false;
  }
  Header& h = out->header;
  h.version = data[p::header::kVersion];
  h.robot_kind = static_cast<p::RobotKind>(data[p::header::kRobotKind]);
  h.message_id = id;
  h.safety = data[p::header::kSafety];
  h.seq = get_u32(data + p::header::kSeq);
  h.ack_seq = get_u32(data + p::header::kAckSeq);
  h.device_time_us = get_u64(data + p::header::kDeviceTimeUs);
  h.payload_length = static_cast<uint16_t>(length);
  std::memcpy(out->payload, data + p::kHeaderSize, length);
  out->payload_size = length;
  ++accepted_;
  return true;
}

size_t Codec::encode(const Header& header, const uint8_t* payload, size_t payload_size,
                     uint8_t* out, size_t capacity) const {
  const size_t total = p::kHeaderSize + payload_size + p::kCrcSize;
  if (payload_size > p::kMaxPayload || capacity < total) return 0;
  // the version that introduced the message, so an older peer reads what it knows
  out[p::header::kVersion] = p::message_version(static_cast<uint8_t>(header.message_id));
  out[p::header::kRobotKind] = static_cast<uint8_t>(kind_);
  out[p::header::kMessageId] = static_cast<uint8_t>(header.message_id);
  out[p::header::kSafety] = header.safety;
  put_u32(out + p::header::kSeq, header.seq);
  put_u32(out + p::header::kAckSeq, header.ack_seq);
  put_u64(out + p::header::kDeviceTimeUs, header.device_time_us);
  put_u16(out + p::header::kPayloadLength, static_cast<uint16_t>(payload_size));
  put_u16(out + p::header::kReserved, 0);
  if (payload_size > 0) std::memcpy(out + p::kHeaderSize, payload, payload_size);
  put_u16(out + p::kHeaderSize + payload_size, crc16(out, p::kHeaderSize + payload_size));
  return total;
}

size_t put_f32_values(const double* values, size_t count, uint8_t* payload) {
  if (count > p::kMaxPayload / 4) count = p::kMaxPayload / 4;
  for (size_t i = 0; i < count; ++i) put_f32(payload + 4 * i, static_cast<float>(values[i]));
  return 4 * count;
}

size_t read_f32_values(const Packet& packet, float* values, size_t capacity) {
  size_t count = packet.payload_size / 4;
  if (count > capacity) count = capacity;
  for (size_t i = 0; i < count; ++i) values[i] = get_f32(packet.payload + 4 * i);
  return count;
}

StartEpisode read_start_episode(const Packet& packet) {
  return StartEpisode{get_u32(packet.payload), get_u32(packet.payload + 4), packet.payload[8]};
}

Configure read_configure(const Packet& packet) {
  return Configure{get_f32(packet.payload), get_u32(packet.payload + 4)};
}

PolicyBegin read_policy_begin(const Packet& packet) {
  return PolicyBegin{get_u32(packet.payload), get_u32(packet.payload + 4)};
}

PolicyChunk read_policy_chunk(const Packet& packet) {
  return PolicyChunk{get_u32(packet.payload), packet.payload + p::kPolicyChunkHeadPayload,
                     packet.payload_size - p::kPolicyChunkHeadPayload};
}

Ack read_ack(const Packet& packet) {
  return Ack{packet.payload[0], static_cast<p::AckStatus>(packet.payload[1]),
             get_u32(packet.payload + 2), get_u32(packet.payload + 6)};
}

size_t put_ack(const Ack& ack, uint8_t* payload) {
  payload[0] = ack.acked_message_id;
  payload[1] = static_cast<uint8_t>(ack.status);
  put_u32(payload + 2, ack.acked_seq);
  put_u32(payload + 6, ack.next_obs_seq);
  return p::kAckPayload;
}

size_t put_safety_trip(uint8_t raised, uint8_t* payload) {
  payload[0] = raised;
  return p::kSafetyTripPayload;
}

size_t put_error(p::ErrorCode code, uint8_t offending_message_id, uint32_t offending_seq,
                 const char* text, uint8_t* payload) {
  payload[0] = static_cast<uint8_t>(code);
  payload[1] = offending_message_id;
  put_u32(payload + 2, offending_seq);
  size_t length = text == nullptr ? 0 : std::strlen(text);
  if (length > p::kErrorMaxText) {
    length = p::kErrorMaxText;
    // never cut inside a character: back off over continuation bytes
    while (length > 0 && (static_cast<uint8_t>(text[length]) & 0xC0) == 0x80) --length;
  }
  std::memcpy(payload + p::kErrorHeadPayload, text, length);
  return p::kErrorHeadPayload + length;
}

bool valid_utf8(const uint8_t* data, size_t size) {
  size_t i = 0;
  while (i < size) {
    const uint8_t lead = data[i];
    size_t extra = 0;
    uint32_t code = 0;
    uint32_t minimum = 0;
    if (lead < 0x80) {
      ++i;
      continue;
    } else if ((lead & 0xE0) == 0xC0) {
      extra = 1;
      code = lead & 0x1Fu;
      minimum = 0x80;
    } else if ((lead & 0xF0) == 0xE0) {
      extra = 2;
      code = lead & 0x0Fu;
      minimum = 0x800;
    } else if ((lead & 0xF8) == 0xF0) {
      extra = 3;
      code = lead & 0x07u;
      minimum = 0x10000;
    } else {
      return false;
    }
    if (size - i <= extra) return false;
    for (size_t k = 1; k <= extra; ++k) {
      if ((data[i + k] & 0xC0) != 0x80) return false;
      code = (code << 6) | (data[i + k] & 0x3Fu);
    }
    if (code < minimum || code > 0x10FFFF || (code >= 0xD800 && code <= 0xDFFF)) return false;
    i += extra + 1;
  }
  return true;
}

}  // namespace robotkit
