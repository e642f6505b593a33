// The C++ codec against packets the Python codec wrote (tests/vectors/codec.json), plus
// random and truncated input (the libFuzzer run in check/ goes further).
#define RK_SUITE "codec"
#include <random>
#include <vector>

#include "../support/check.h"
#include "../support/json.h"
#include "robotkit/codec.h"
#include "robotkit/framing.h"

using robotkit::Codec;
using robotkit::Packet;
using robotkit::Reject;
namespace p = robotkit::protocol;

namespace {

std::string to_hex(const uint8_t* data, size_t size) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (size_t i = 0; i < size; ++i) {
    out += digits[data[i] >> 4];
    out += digits[data[i] & 15];
  }
  return out;
}

const rk_json::Value& vectors() {
  static const rk_json::Value data = rk_json::load_vectors("codec.json");
  return data;
}

}  // namespace

RK_TEST(python_packets_decode_and_reencode) {
  int count = 0;
  for (const rk_json::Value& c : vectors()["valid"].items) {
    const std::string name = c["name"].str();
    Codec codec(static_cast<p::RobotKind>(c["kind"].integer()));
    const std::vector<uint8_t> bytes = rk_json::hex(c["packet"].str());
    Packet packet{};
    RK_REQUIRE(codec.decode(bytes.data(), bytes.size(), &packet));
    const robotkit::Header& h = packet.header;
    RK_CHECK_MSG(static_cast<int>(h.message_id) == c["message_id"].integer(), name);
    RK_CHECK_MSG(h.seq == c["seq"].uinteger(), name);
    RK_CHECK_MSG(h.ack_seq == c["ack_seq"].uinteger(), name);
    RK_CHECK_MSG(h.device_time_us == c["device_time_us"].uinteger(), name);
    RK_CHECK_MSG(h.safety == c["safety"].integer(), name);
    RK_CHECK_MSG(to_hex(packet.payload, packet.payload_size) == c["payload"].str(), name);
    if (c.has("values")) {
      float values[32];
      const size_t n = robotkit::read_f32_values(packet, values, 32);
      RK_REQUIRE(n == c["values"].size());
      for (size_t k = 0; k < n; ++k) {
        RK_CHECK_NEAR(static_cast<double>(values[k]), c["values"][k].num(), 0.0);
      }
    }
    // the C++ encoder writes the very same bytes
    uint8_t out[p::kMaxPacketSize];
    const size_t size = codec.encode(h, packet.payload, packet.payload_size, out, sizeof out);
    RK_CHECK_MSG(to_hex(out, size) == c["packet"].str(), name);
    // and the same COBS frame
    uint8_t frame[p::kMaxEncodedFrame];
    const size_t framed = robotkit::cobs_encode(out, size, frame, sizeof frame);
    RK_REQUIRE(framed > 0 && framed + 1 <= sizeof frame);
    frame[framed] = 0;
    RK_CHECK_MSG(to_hex(frame, framed + 1) == c["frame"].str(), name);
    RK_CHECK(codec.rejected_total() == 0);
    ++count;
  }
  RK_CHECK(count > 20);
}

RK_TEST(python_rejections_have_the_same_reason) {
  for (const rk_json::Value& c : vectors()["rejected"].items) {
    const std::string name = c["name"].str();
    Codec codec(static_cast<p::RobotKind>(c["kind"].integer()));
    const std::vector<uint8_t> bytes = rk_json::hex(c["packet"].str());
    Packet packet{};
    RK_CHECK_MSG(!codec.decode(bytes.data(), bytes.size(), &packet), name);
    RK_CHECK_MSG(c["reason"].str() == robotkit::reject_name(codec.last_reject()),
                 name + ": " + robotkit::reject_name(codec.last_reject()) + " vs " +
                     c["reason"].str());
    RK_CHECK_MSG(codec.rejected(codec.last_reject()) == 1 && codec.rejected_total() == 1, name);
  }
}

RK_TEST(cobs_and_crc_match_python) {
  for (const rk_json::Value& c : vectors()["cobs"].items) {
    const std::vector<uint8_t> data = rk_json::hex(c["data"].str());
    std::vector<uint8_t> out(robotkit::cobs_max_encoded(data.size()));
    const size_t n = robotkit::cobs_encode(data.data(), data.size(), out.data(), out.size());
    RK_CHECK(to_hex(out.data(), n) == c["encoded"].str());
    std::vector<uint8_t> back(data.size() + 1);
    size_t decoded = 0;
    RK_CHECK(robotkit::cobs_decode(out.data(), n, back.data(), back.size(), &decoded));
    RK_CHECK(decoded == data.size() && to_hex(back.data(), decoded) == c["data"].str());
  }
  for (const rk_json::Value& c : vectors()["crc"].items) {
    const std::vector<uint8_t> data = rk_json::hex(c["data"].str());
    RK_CHECK_EQ(robotkit::crc16(data.data(), data.size()), c["crc"].integer());
  }
  const uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  RK_CHECK(robotkit::crc16(check, sizeof check) == p::kCrcCheck);
}

RK_TEST(splitter_matches_python) {
  const rk_json::Value& split = vectors()["splitter"];
  const std::vector<uint8_t> stream = rk_json::hex(split["stream"].str());
  robotkit::FrameSplitter splitter;
  std::vector<std::string> frames;
  for (uint8_t byte : stream) {
    if (splitter.feed(byte)) frames.push_back(to_hex(splitter.frame(), splitter.size()));
  }
  RK_REQUIRE(frames.size() == split["frames"].size());
  for (size_t k = 0; k < frames.size(); ++k) RK_CHECK(frames[k] == split["frames"][k].str());
  RK_CHECK_EQ(splitter.oversized(), split["oversized"].integer());
}

RK_TEST(random_and_truncated_input_never_decodes_wrongly) {
  std::mt19937 rng(6);
  Codec codec(p::RobotKind::kPendulum);
  Packet packet{};
  uint8_t buffer[400];
  for (int k = 0; k < 20000; ++k) {
    const size_t size = rng() % sizeof buffer;
    for (size_t i = 0; i < size; ++i) buffer[i] = static_cast<uint8_t>(rng());
    if (size > 3 && (k & 1)) buffer[0] = 1, buffer[1] = 1;  // past the cheap checks
    codec.decode(buffer, size, &packet);
  }
  // every prefix of every valid packet is refused, and only the whole packet decodes
  for (const rk_json::Value& c : vectors()["valid"].items) {
    if (c["kind"].integer() != 1) continue;
    const std::vector<uint8_t> bytes = rk_json::hex(c["packet"].str());
    for (size_t cut = 0; cut < bytes.size(); ++cut) {
      std::vector<uint8_t> prefix(bytes.begin(), bytes.begin() + static_cast<long>(cut));
      RK_CHECK(!codec.decode(prefix.data(), prefix.size(), &packet));
    }
    RK_CHECK(codec.decode(bytes.data(), bytes.size(), &packet));
  }
  RK_CHECK(!codec.decode(nullptr, 10, &packet));
  RK_CHECK(codec.accepted() > 0 && codec.rejected_total() > 20000);
}

RK_TEST(typed_payloads_round_trip) {
  Codec codec(p::RobotKind::kPendulum);
  uint8_t payload[p::kMaxPayload];
  uint8_t out[p::kMaxPacketSize];
  Packet packet{};
  robotkit::Header h;
  h.message_id = p::MessageId::kError;
  const char* long_text =
      "\xce\xb8 1234567890123456789012345678901234567890123456789012345678901234";
  size_t n = robotkit::put_error(p::ErrorCode::kBadAction, 0x10, 7, long_text, payload);
  RK_CHECK(n <= p::kErrorHeadPayload + p::kErrorMaxText);
  size_t size = codec.encode(h, payload, n, out, sizeof out);
  RK_CHECK(codec.decode(out, size, &packet));  // the cut kept the text valid UTF-8
  h.message_id = p::MessageId::kAck;
  n = robotkit::put_ack({0x21, p::AckStatus::kOk, 8, 100}, payload);
  size = codec.encode(h, payload, n, out, sizeof out);
  RK_REQUIRE(codec.decode(out, size, &packet));
  const robotkit::Ack ack = robotkit::read_ack(packet);
  RK_CHECK(ack.acked_seq == 8 && ack.next_obs_seq == 100 && ack.acked_message_id == 0x21);
  RK_CHECK(codec.encode(h, payload, p::kMaxPayload + 1, out, sizeof out) == 0);
  RK_CHECK(codec.encode(h, payload, 10, out, 20) == 0);
}

RK_TEST_MAIN()
